import os

# Tests run on the CPU with exact float32 matmuls, whatever machine they land on.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")

import sys  # noqa: E402

# The tiny Hugging Face fixtures are shared by the encoder tests and the data tests.
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "encoders"))

"""jaxnav.client on a robot's computer: a fresh environment holding numpy, websockets and msgpack only
(`make install-dev` builds it as .venv-client), talking to a real `jaxnav serve`."""

import json
import os
import subprocess

import numpy as np
import pytest

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))
PYTHON = os.environ.get("JAXNAV_CLIENT_PYTHON", os.path.join(ROOT, ".venv-client", "bin", "python"))

SCRIPT = """
import importlib.util, json, sys
sys.path.insert(0, sys.argv[1])  # the source tree, not an install: nothing of jaxnav's dependencies comes along
import numpy as np
from jaxnav.client import PolicyClient
heavy = [m for m in ("jax", "flax", "torch", "transformers", "PIL", "scipy") if importlib.util.find_spec(m)]
loaded = [m for m in ("jax", "flax", "torch", "transformers") if m in sys.modules]
with PolicyClient(sys.argv[2]) as client:
    client.start("Go to the fridge.", list(client.metadata["waypoints"]))
    d = client.decide(state_image=np.full((224, 224, 3), 90, np.uint8))
    client.end()
print(json.dumps({"heavy": heavy, "loaded": loaded, "choice": d.choice, "p": d.probabilities}))
"""


@pytest.mark.slow
def test_the_client_runs_where_only_numpy_websockets_and_msgpack_are_installed(server):
    if not os.path.isfile(PYTHON):
        pytest.fail(f"{PYTHON} is missing: `make install-dev` builds the client-only environment")
    out = subprocess.run([PYTHON, "-I", "-c", SCRIPT, ROOT, server.url], capture_output=True, text=True, timeout=300)
    assert out.returncode == 0, out.stderr[-2000:]
    got = json.loads(out.stdout)
    assert got["heavy"] == [] and got["loaded"] == []  # none of the model's stack is there, none was needed
    from jaxnav.client import PolicyClient

    with PolicyClient(server.url) as client:  # the same decision from this environment
        client.start("Go to the fridge.", list(client.metadata["waypoints"]))
        d = client.decide(state_image=np.full((224, 224, 3), 90, np.uint8))
    assert got["choice"] == d.choice
    np.testing.assert_allclose(list(got["p"].values()), list(d.probabilities.values()), atol=1e-6)

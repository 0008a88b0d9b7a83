import os
import tempfile

# Tests run on the CPU with exact float32 matmuls, whatever machine they land on.
os.environ.setdefault("JAX_PLATFORMS", "cpu")
os.environ.setdefault("JAX_DEFAULT_MATMUL_PRECISION", "highest")
# The numba kernels check every index under test: unchecked, an off-by-one silently reads a neighbour's
# memory (a mutation study found such reads surviving). Numba's disk cache ignores the flag, so the
# checked builds are cached apart from the ones users run.
os.environ.setdefault("NUMBA_BOUNDSCHECK", "1")
os.environ.setdefault("NUMBA_CACHE_DIR", os.path.join(tempfile.gettempdir(), "jaxnav-numba-boundscheck"))
# Many tests (and the scripts and CLIs they run in subprocesses, which inherit the variables) compile
# the same small models: XLA's persistent cache, fresh for each session, compiles each of them once.
os.environ.setdefault("JAX_COMPILATION_CACHE_DIR", tempfile.mkdtemp(prefix="jaxnav-xla-cache-"))
os.environ.setdefault("JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS", "0")

import sys  # noqa: E402

# The tiny Hugging Face fixtures are shared by the encoder tests and the data tests.
sys.path.insert(0, os.path.join(os.path.dirname(__file__), "encoders"))

import pytest  # noqa: E402

from jaxnav.serve.process import ServerProcess  # noqa: E402


@pytest.fixture(scope="session")
def tiny_encoder_folder(tmp_path_factory):
    """A random-init vilt-tiny written as HF writes a model (needs transformers)."""
    pytest.importorskip("transformers")
    from jaxnav.encoders.random_init import write_random_encoder

    return write_random_encoder("vilt-tiny", str(tmp_path_factory.mktemp("encoders") / "vilt-tiny"), seed=0)


@pytest.fixture(scope="session")
def virtual_dataset_folder(tmp_path_factory):
    """Six expert episodes of office-virtual (seeds 0..5)."""
    from jaxnav.data.episodes import collect

    folder = str(tmp_path_factory.mktemp("data") / "virtual")
    collect("office-virtual", 6, folder, seed=0, progress=False)
    return folder


@pytest.fixture(scope="session")
def served_run(tmp_path_factory, virtual_dataset_folder, tiny_encoder_folder):
    """A small policy trained until it takes several waypoints before EOS (not a near-random one, whose
    choices would all be EOS)."""
    from jaxnav.cli import main

    run = str(tmp_path_factory.mktemp("served") / "run")
    small = ["--epochs", "30", "--warmup", "2", "--layers", "1", "--d-model", "16", "--heads", "2"]
    assert (
        main(["train", "--data", virtual_dataset_folder, "--encoder", tiny_encoder_folder, "--out", run, *small]) == 0
    )
    return run


@pytest.fixture(scope="session")
def server(served_run):
    served = ServerProcess(served_run)
    yield served
    assert served.stop() == 0, served.errors()  # SIGTERM: a clean stop


def pytest_collection_modifyitems(config, items):
    """Modules by their count of slow tests, most first, each module's tests kept together (for its
    fixtures): the workers start the long tests early and the short ones fill the end, instead of one
    long test running alone on a core while the other waits."""
    slow: dict[str, int] = {}
    for item in items:
        slow[item.fspath.strpath] = slow.get(item.fspath.strpath, 0) + bool(item.get_closest_marker("slow"))
    items.sort(key=lambda item: -slow[item.fspath.strpath])


SHARED_MAPS = os.path.join(os.path.dirname(__file__), "..", "..", "shared", "maps")


@pytest.fixture
def shared_map():
    """name -> the map.yaml of one of the real maps in ../shared/maps ("aws_small_house"); the test is
    skipped where that folder is not beside the checkout."""

    def find(name: str) -> str:
        path = os.path.join(SHARED_MAPS, name, "map.yaml")
        if not os.path.isfile(path):
            pytest.skip("../shared/maps is not beside this checkout")
        return path

    return find


@pytest.fixture
def forbid_worker_processes(monkeypatch):
    """A call that makes concurrent.futures.ProcessPoolExecutor fail from then on: what runs after it
    must run in this process."""
    import concurrent.futures

    def no_pool(*args, **kwargs):
        raise AssertionError("a worker process was started for one episode")

    return lambda: monkeypatch.setattr(concurrent.futures, "ProcessPoolExecutor", no_pool)

"""A second `jaxnav serve` with short timeouts, a token and small limits (the run and the shared
server are tests/conftest.py's)."""

import os

import pytest

from jaxnav.serve.process import ServerProcess


@pytest.fixture(scope="module")
def strict_server(served_run, tmp_path_factory):
    """Short timeouts, a token, small limits, no batching."""
    token = tmp_path_factory.mktemp("token") / "token"
    token.write_text("s3cret-token-for-the-tests\n")
    os.chmod(token, 0o600)
    flags = ["--token-file", str(token), "--session-timeout-s", "3", "--reconnect-grace-s", "1.5",
             "--max-sessions", "3", "--max-message-mb", "2", "--max-batch", "1", "--max-options", "9"]  # fmt: skip
    served = ServerProcess(served_run, *flags)
    served.token = "s3cret-token-for-the-tests"
    yield served
    served.stop()

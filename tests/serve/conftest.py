"""A trained run, and `jaxnav serve` on it in a subprocess on localhost, for the server's tests."""

import os
import queue
import subprocess
import sys
import threading

import pytest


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


class Served:
    """A `jaxnav serve` subprocess: its url once it listens; stop() ends it and returns its stderr."""

    def __init__(self, run: str, *flags: str):
        command = [sys.executable, "-m", "jaxnav.cli", "serve", "--run", run, "--port", "0", *flags]
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines: queue.Queue = queue.Queue()
        threading.Thread(target=lambda: [lines.put(x) for x in self.process.stdout], daemon=True).start()
        self.stderr: list[str] = []
        threading.Thread(target=lambda: self.stderr.extend(self.process.stderr), daemon=True).start()
        try:
            line = lines.get(timeout=600)  # the start loads the run and compiles the encoder
        except queue.Empty:
            self.stop()
            raise RuntimeError("jaxnav serve did not start: " + "".join(self.stderr)[-2000:]) from None
        assert line.startswith("jaxnav serve: listening on ws://127.0.0.1:"), line + "".join(self.stderr)
        self.url = line.split()[4]

    def stop(self) -> str:
        self.process.terminate()
        self.process.wait(timeout=60)
        return "".join(self.stderr)


@pytest.fixture(scope="module")
def server(served_run):
    served = Served(served_run)
    yield served
    served.stop()
    assert served.process.returncode == 0, "".join(served.stderr)[-2000:]  # SIGTERM: a clean stop


@pytest.fixture(scope="module")
def strict_server(served_run, tmp_path_factory):
    """Short timeouts, a token, small limits, no batching."""
    token = tmp_path_factory.mktemp("token") / "token"
    token.write_text("s3cret-token-for-the-tests\n")
    os.chmod(token, 0o600)
    flags = ["--token-file", str(token), "--session-timeout-s", "3", "--reconnect-grace-s", "1.5",
             "--max-sessions", "3", "--max-message-mb", "0.5", "--max-batch", "1", "--max-options", "9"]  # fmt: skip
    served = Served(served_run, *flags)
    served.token = "s3cret-token-for-the-tests"
    yield served
    served.stop()

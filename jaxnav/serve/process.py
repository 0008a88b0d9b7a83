"""`jaxnav serve` in a child process, for scripts, notebooks and tests that need a real server beside them.

with ServerProcess("checkpoints/real", "--max-batch", "1") as server:
    PolicyClient(server.url).start(...)
"""

from __future__ import annotations

import queue
import subprocess
import sys
import threading
from typing import Any


class ServerProcess:
    """Starts `jaxnav serve --run RUN --port 0 [flags]` and waits until it listens; `url` is where."""

    def __init__(self, run: str, *flags: str, start_timeout_s: float = 900.0):
        command = [sys.executable, "-m", "jaxnav.cli", "serve", "--run", run, "--port", "0", *flags]
        self.process = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        lines: queue.Queue = queue.Queue()
        threading.Thread(target=lambda: [lines.put(x) for x in self.process.stdout], daemon=True).start()
        self.stderr: list[str] = []
        threading.Thread(target=lambda: self.stderr.extend(self.process.stderr), daemon=True).start()
        try:
            line = lines.get(timeout=start_timeout_s)  # it loads the run and compiles the encoder first
        except queue.Empty:
            self.stop()
            raise RuntimeError("jaxnav serve did not start: " + self.errors()) from None
        if not line.startswith("jaxnav serve: listening on ws://"):
            self.stop()
            raise RuntimeError(f"jaxnav serve said {line.strip()!r}: " + self.errors())
        self.url = line.split()[4]

    def errors(self) -> str:
        self.process.poll()
        return "".join(self.stderr)[-2000:]

    def stop(self) -> int:
        """SIGTERM (the server closes its sessions and exits 0), and the exit status."""
        if self.process.poll() is None:
            self.process.terminate()
        return self.process.wait(timeout=60)

    def __enter__(self) -> ServerProcess:
        return self

    def __exit__(self, *exc: Any) -> None:
        self.stop()

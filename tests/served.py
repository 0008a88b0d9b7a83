"""`jaxnav serve` in a subprocess on localhost, for the tests of the server, the client and eval --server."""

import queue
import subprocess
import sys
import threading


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

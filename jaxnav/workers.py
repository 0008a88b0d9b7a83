"""Worker processes that never outlive the command that started them.

A ProcessPoolExecutor's workers keep running when their parent is killed with SIGKILL (nothing runs in
the parent to stop them), and a collection's workers would go on writing into its folder. Each pool's
initializer calls `die_with_parent()` first: on Linux the kernel sends the worker SIGKILL when its
parent dies (prctl PR_SET_PDEATHSIG); elsewhere a daemon thread checks every second whether the worker
has been orphaned, and exits it.
"""

from __future__ import annotations

import ctypes
import os
import signal
import sys
import threading
import time

PR_SET_PDEATHSIG = 1  # linux/prctl.h


def die_with_parent(parent: int | None = None) -> None:
    """Arrange for this process to end when `parent` (default: the process that started it) does."""
    if parent is None:
        import multiprocessing

        # The starter's pid as multiprocessing recorded it: getppid() now would already be init's when
        # the parent died while this worker was still importing.
        starter = multiprocessing.parent_process()
        parent = starter.pid if starter is not None and starter.pid else os.getppid()
    if sys.platform.startswith("linux"):
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            if libc.prctl(PR_SET_PDEATHSIG, signal.SIGKILL, 0, 0, 0) == 0:
                if os.getppid() != parent:  # the parent died before prctl took effect
                    os._exit(1)
                return
        except (OSError, AttributeError):
            pass

    def watch() -> None:
        while os.getppid() == parent:
            time.sleep(1.0)
        os._exit(1)

    threading.Thread(target=watch, name="die-with-parent", daemon=True).start()

"""Helper processes end with the process that started them, however it ends.

Owns two guards. The Prefect server ``arter run`` starts is a child process: on Linux it is
started with ``PR_SET_PDEATHSIG`` so the kernel sends it SIGTERM when its parent dies, even
by SIGKILL or an interrupt that skips the context manager's clean-up. The process runner's
spawned workers belong to Prefect's pool, which offers no start hook: the first stage item
a worker runs starts a daemon thread that ends the worker once it has been re-parented
(its parent died). Without them an interrupted ``arter sweep`` left its server and two busy
workers running (seen on 2026-12-18).
"""

from __future__ import annotations

import ctypes
import multiprocessing
import os
import signal
import sys
import threading
import time

PR_SET_PDEATHSIG = 1  # <linux/prctl.h>
POLL_S = 1.0

_watching = False
_lock = threading.Lock()


def die_with_parent() -> None:
    """``preexec_fn`` for ``subprocess.Popen``: SIGTERM this child when its parent dies
    (Linux; elsewhere nothing). The kernel watches the thread that started the child, so
    start it from a thread that lives as long as the child should (the CLI's main thread)."""
    if sys.platform.startswith("linux"):
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0)


def watch_parent(poll_s: float = POLL_S) -> bool:
    """In a spawned worker process, exit once the parent is gone; True when the watch runs.

    Idempotent, and a no-op in a main process (a flow run in the foreground must outlive
    the shell that started it with ``nohup``).
    """
    global _watching
    if multiprocessing.parent_process() is None:
        return False
    with _lock:
        if _watching:
            return True
        _watching = True
    parent = os.getppid()

    def watch() -> None:
        while True:
            time.sleep(poll_s)
            if os.getppid() != parent:
                os._exit(1)  # nothing to clean up: the run that wanted our result is gone

    threading.Thread(target=watch, name="arter-parent-watch", daemon=True).start()
    return True

"""
Worker processes that do not outlive the process that started them.

A benchmark runner killed mid-sweep (SIGKILL, the end of a session, a closed terminal) must not leave its workers
training on: an orphaned worker burns a core for nothing (its result is never written) and, when the sweep is
re-run, trains the same run beside its successor, both writing that run's checkpoints. Each worker calls
:func:`exit_with_parent` when it starts (the pool's ``initializer``); a subprocess gets the same through
:func:`preexec_exit_with_parent` (``preexec_fn``).
"""

import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time

PR_SET_PDEATHSIG = 1  # linux/prctl.h
POLL_SECONDS = 1.0


def _set_parent_death_signal() -> bool:
    """Linux: have the kernel send this process SIGTERM when its parent exits; False where that is unavailable."""
    if not sys.platform.startswith("linux"):
        return False
    try:
        libc = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
        return libc.prctl(PR_SET_PDEATHSIG, signal.SIGTERM, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def exit_with_parent(parent_pid: int) -> None:
    """
    End this process (SIGTERM to itself) when ``parent_pid`` is no longer its parent: at once through the kernel
    on Linux, else within :data:`POLL_SECONDS` through a daemon thread that watches ``os.getppid()``.

    :param parent_pid: the pid of the process that started this one (``os.getpid()`` there)
    """
    if not _set_parent_death_signal():
        def watch() -> None:
            while os.getppid() == parent_pid:
                time.sleep(POLL_SECONDS)
            os.kill(os.getpid(), signal.SIGTERM)

        threading.Thread(target=watch, name="exit-with-parent", daemon=True).start()
    if os.getppid() != parent_pid:  # the parent was gone before the signal was set
        os.kill(os.getpid(), signal.SIGTERM)


def preexec_exit_with_parent() -> None:
    """``preexec_fn`` of a subprocess that must end with the process that starts it (Linux; elsewhere nothing)."""
    _set_parent_death_signal()

"""
Worker processes that do not outlive the process that started them.

A benchmark runner killed mid-sweep (SIGKILL, the end of a session, a closed terminal) must not leave its workers
training on: an orphaned worker burns a core for nothing (its result is never written) and, when the sweep is
re-run, trains the same run beside its successor, both writing that run's checkpoints. Each worker calls
:func:`exit_with_parent` when it starts (the pool's ``initializer``); a subprocess gets the same through
:func:`preexec_exit_with_parent` (``preexec_fn``).
"""

import contextlib
import ctypes
import ctypes.util
import os
import signal
import sys
import threading
import time
from collections.abc import Iterator
from typing import Any

from sb3_intsac.stopping import StopRequest, request_stop_on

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


WORKER_STOP: StopRequest | None = None  # in a runner's worker (:func:`start_worker`): whether it was told to stop
_RUNNER_PID: int | None = None
_IN_RUN = False


def start_worker(parent_pid: int) -> None:
    """
    The ``initializer`` of a runner's worker. SIGTERM asks it to stop (:data:`WORKER_STOP`): the run in progress
    saves its checkpoint and ends (``sb3_intsac.stopping``; see :func:`worker_run`), a run not yet started does not
    start. It gets one when the runner is stopped (the runner forwards its SIGTERM and Ctrl-C: the terminal's SIGINT
    is ignored here, so that it never ends a run mid-step) and when the runner ends (:func:`exit_with_parent`); an
    idle worker whose runner is gone exits at once.

    :param parent_pid: the runner's pid
    """
    global WORKER_STOP, _RUNNER_PID
    WORKER_STOP, _RUNNER_PID = StopRequest(), parent_pid
    request_stop_on(WORKER_STOP, signal.SIGTERM)
    previous = signal.getsignal(signal.SIGTERM)

    def on_sigterm(signum: int, frame: Any) -> None:
        if not _IN_RUN and os.getppid() != parent_pid:  # idle, and no runner to give a result to
            os._exit(128 + signum)
        if callable(previous):  # the handler that sets WORKER_STOP
            previous(signum, frame)

    signal.signal(signal.SIGTERM, on_sigterm)
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    exit_with_parent(parent_pid)


@contextlib.contextmanager
def worker_run() -> Iterator[None]:
    """
    Around one run in a worker: a worker told to stop whose runner is gone exits once the run has ended (saved its
    checkpoint), instead of waiting for work that will not come. Outside a worker it does nothing.
    """
    global _IN_RUN
    _IN_RUN = True
    try:
        yield
    finally:
        _IN_RUN = False
        if WORKER_STOP and _RUNNER_PID is not None and os.getppid() != _RUNNER_PID:
            os._exit(128 + signal.SIGTERM)


def preexec_exit_with_parent() -> None:
    """``preexec_fn`` of a subprocess that must end with the process that starts it (Linux; elsewhere nothing)."""
    _set_parent_death_signal()

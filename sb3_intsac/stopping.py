"""
A training loop that a signal stops cleanly, at its next env step, instead of killing it.

``timeout``, Slurm, ``docker stop`` and systemd end a job with SIGTERM, which by default ends Python at once:
whatever the run trained since its last save is lost. While :func:`stop_on_signals` holds, such a signal only
*requests* a stop (:class:`StopRequest`); :class:`StopTrainingOnRequest`, an SB3 callback, ends ``learn`` at the
next env step, where the model, its replay buffer and its env are consistent, so that the caller saves what it
saves at the end of training (the launcher: the model, as after Ctrl-C; ``benchmarks.compare``: a checkpoint). A
second signal while the first is being served raises ``KeyboardInterrupt`` at once, for a user who will not wait.
"""

import contextlib
import signal
import threading
from collections.abc import Iterator
from types import FrameType
from typing import Any

from stable_baselines3.common.callbacks import BaseCallback


class StopRequest:
    """Whether a stop was requested, and by which signal (``"SIGTERM"``); None while none was."""

    def __init__(self) -> None:
        self.signal: str | None = None

    def __bool__(self) -> bool:
        return self.signal is not None


def request_stop_on(request: StopRequest, *signals: signal.Signals) -> dict[int, Any]:
    """
    From now on each of ``signals`` sets ``request`` instead of ending the process (a second one, once it is set,
    raises ``KeyboardInterrupt``). Python's handlers can only be set from the main thread: elsewhere nothing is
    installed.

    :param request: the request the signals set
    :param signals: the signals (``signal.SIGTERM``)
    :return: the handlers they had, to put back
    """
    if threading.current_thread() is not threading.main_thread():
        return {}

    def handler(signum: int, frame: FrameType | None) -> None:
        if request:
            raise KeyboardInterrupt(f"{signal.Signals(signum).name} again, while stopping")
        request.signal = signal.Signals(signum).name

    return {signum: signal.signal(signum, handler) for signum in signals}


@contextlib.contextmanager
def stop_on_signals(*signals: signal.Signals, request: StopRequest | None = None) -> Iterator[StopRequest]:
    """
    While the block runs, each of ``signals`` requests a stop instead of ending the process (:func:`request_stop_on`);
    then the previous handlers come back.

    :param signals: the signals that request a stop (``signal.SIGTERM``)
    :param request: the request they set (one that outlives the block, say a worker process's); a new one if None
    :return: the request
    """
    request = StopRequest() if request is None else request
    previous = request_stop_on(request, *signals)
    try:
        yield request
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


class TrainingStopped(RuntimeError):
    """A run that a stop request ended before its budget."""


class StopTrainingOnRequest(BaseCallback):
    """
    End ``learn`` at the first env step after a stop was requested.

    SB3 checks a callback's ``on_step`` right after the env step, before it stores the transition: the stopped run
    counts that step in ``num_timesteps`` and does not store it (one transition of the episode in flight).

    :param request: the request (:func:`stop_on_signals`)
    """

    def __init__(self, request: StopRequest) -> None:
        super().__init__()
        self.request = request

    def _on_step(self) -> bool:
        return not self.request

"""
Where runs execute: a local pool of fresh processes (one torch thread each), or Ray tasks of one CPU each; either
way the outcomes come back to the runner as the runs finish.
"""

import contextlib
import multiprocessing
import os
import signal
import sys
import threading
from collections.abc import Iterator
from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait
from typing import Any

import benchmarks
from benchmarks.runner import lifetime
from benchmarks.runner.algos import Run
from benchmarks.runner.train import run_one
from sb3_intsac.stopping import TrainingStopped

Outcome = tuple[Run, dict[str, Any] | None, BaseException | None]


def execute_local(todo: list[Run], workers: int) -> Iterator[Outcome]:
    """
    Run ``todo`` on a local pool of ``workers`` fresh processes (one torch thread each).

    :param todo: the runs
    :param workers: the pool's size
    :return: ``(run, output, None)``, or ``(run, None, error)`` for a run that raised, as the runs finish
    """
    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # a worker ends with the runner: a killed runner leaves no run training on (the re-run would train it twice)
    pool = ProcessPoolExecutor(
        workers, mp_context=multiprocessing.get_context("spawn"), initializer=lifetime.start_worker, initargs=(os.getpid(),)
    )
    stopping: list[str] = []

    def stop(signum: int, frame: Any) -> None:
        """SIGTERM or Ctrl-C: each run in progress saves its checkpoint and ends; no other run starts."""
        name = signal.Signals(signum).name
        if not stopping:
            print(
                f"{name}: stopping; each run in progress saves its checkpoint and ends (again: at once)",
                file=sys.stderr,
                flush=True,
            )
        stopping.append(name)
        for child in multiprocessing.active_children():
            with contextlib.suppress(ProcessLookupError):
                os.kill(child.pid, signal.SIGTERM)  # type: ignore[arg-type]

    previous = (
        {signum: signal.signal(signum, stop) for signum in (signal.SIGTERM, signal.SIGINT)}
        if threading.current_thread() is threading.main_thread()
        else {}
    )  # handlers: main thread only
    try:
        pending = {pool.submit(run_one, run): run for run in todo}
        while pending:
            finished, _ = wait(pending, timeout=1.0, return_when=FIRST_COMPLETED)
            if stopping:
                for future in pending:
                    future.cancel()  # those not started
            for future in finished:
                run = pending.pop(future)
                if future.cancelled():
                    yield run, None, TrainingStopped(f"not started: the sweep was stopped by {stopping[0]}")
                    continue
                error = future.exception()
                yield run, None if error else future.result(), error
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)
        pool.shutdown(wait=True, cancel_futures=True)


def execute_ray(todo: list[Run], address: str, workers: int) -> Iterator[Outcome]:
    """
    Run ``todo`` as Ray tasks of one CPU each; the results come back to this process.

    :param todo: the runs
    :param address: a Ray cluster's address, ``auto``, or ``local`` (a fresh local instance of ``workers`` CPUs)
    :param workers: CPUs of the local instance (ignored for a cluster)
    :return: ``(run, output, None)``, or ``(run, None, error)`` for a run that raised, as the runs finish
    """
    try:
        import ray
    except ImportError as error:
        raise SystemExit('error: --ray-address needs Ray: pip install "sb3-intsac[ray]"') from error

    env_vars = {"OMP_NUM_THREADS": "1"}
    if "SB3_INTSAC_POWERGYM_DATA" in os.environ:
        env_vars["SB3_INTSAC_POWERGYM_DATA"] = os.environ["SB3_INTSAC_POWERGYM_DATA"]
    # Ship the benchmark code with the tasks: the nodes need sb3-intsac installed, not this checkout
    ray.cloudpickle.register_pickle_by_value(benchmarks)
    init = dict(num_cpus=workers, include_dashboard=False) if address == "local" else dict(address=address)
    ray.init(**init, runtime_env={"env_vars": env_vars}, log_to_driver=True)
    try:
        task = ray.remote(num_cpus=1)(run_one)
        pending = {task.remote(run): run for run in todo}
        while pending:
            finished, _ = ray.wait(list(pending), num_returns=1)
            for ref in finished:
                run = pending.pop(ref)
                try:
                    yield run, ray.get(ref), None
                except ray.exceptions.RayError as error:
                    yield run, None, error
    finally:
        for ref in pending:
            ray.cancel(ref, force=True)
        ray.shutdown()

"""
One run: train a learner (from its last checkpoint where there is one) and evaluate it along the way, or evaluate
a baseline that does not learn; executed in a worker process or a Ray task (:mod:`benchmarks.runner.execute`).
"""

import contextlib
import importlib.metadata
import io
import os
import platform
import signal
import tempfile
import time
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.vec_env import VecNormalize

from benchmarks.runner import checkpoint, lifetime
from benchmarks.runner.algos import BASELINES, Run
from benchmarks.runner.spec import EntryChanged, changed_entry, checkpoint_spec, extension
from benchmarks.runner.zoo import CheckpointEvery, EpisodeTerms, experiment_manager, recorded_hyperparams, run_evaluation
from sb3_intsac.buffers import end_stored_episodes
from sb3_intsac.stopping import StopTrainingOnRequest, TrainingStopped, stop_on_signals
from sb3_intsac.zoo import import_env_packages, register_algorithm

ORACLE_HOURS = 3.0  # the longest search the oracle baseline may take for one run's evaluation (its estimate first)
PROGRESS_S = 60.0  # a baseline's evaluation says where it is after each env step at least this long after its last word


def run_one(run: Run) -> dict[str, Any]:
    """
    Train and evaluate one run (or evaluate a baseline) and return its result.

    :param run: the run's specification (see :func:`make_runs`)
    :return: ``curve``, ``hyperparams``, ``resumed_from`` (the steps at which the run continued from a checkpoint),
        ``wall_time`` (over all legs of a resumed run, up to the checkpoints they continued from), ``cpu_time`` (of
        this leg), ``versions`` and ``machine``; the runner adds the rest of the result file
    """
    with lifetime.worker_run():
        return _run_one(run)


def _run_one(run: Run) -> dict[str, Any]:
    if lifetime.WORKER_STOP:  # queued in the pool when the sweep was stopped
        raise TrainingStopped(f"not started: the sweep was stopped by {lifetime.WORKER_STOP.signal}")

    torch.set_num_threads(1)

    register_algorithm()
    import_env_packages()
    start, cpu_start = time.time(), time.process_time()
    label = run.label
    resumed_from: list[int] = []
    budgets = [run.timesteps]
    if run.algo in BASELINES:
        curve, hyperparams = _evaluate_baseline(run, start, label), {}
    else:
        claim = checkpoint.claim(Path(run.checkpoint["run_dir"])) if run.checkpoint else contextlib.nullcontext()
        with claim:  # no other process trains this run beside this one (RunInProgress)
            curve, hyperparams, resumed_from, earlier, budgets = _train(run, start, label)
        start -= earlier  # a resumed run's wall-clock time counts its earlier legs (up to their checkpoint)
    return dict(
        curve=curve,
        hyperparams=hyperparams,
        resumed_from=resumed_from,
        extension=extension(budgets, hyperparams),
        wall_time=time.time() - start,
        cpu_time=time.process_time() - cpu_start,
        versions=versions(),
        machine=dict(platform=platform.platform(), python=platform.python_version(), cpu_count=os.cpu_count()),
    )


def _train(run: Run, start: float, label: str) -> tuple[list[dict[str, Any]], dict[str, Any], list[int], float, list[int]]:
    """
    Train one run, from its last checkpoint where there is one, and evaluate it along the way.

    :return: the curve, the hyperparameters, the steps it was resumed at, the wall-clock seconds of its earlier
        legs (0 for a run that started from step 0), and the budget of each leg (more than one for an extension)
    """
    curve: list[dict[str, Any]] = []
    resumed_from: list[int] = []
    budgets = [run.timesteps]
    earlier = 0.0
    checkpointing = run.checkpoint
    with tempfile.TemporaryDirectory(prefix="sb3_intsac_benchmark_") as log_folder:
        manager = experiment_manager(run, log_folder)
        with contextlib.redirect_stdout(io.StringIO()):  # rl_zoo3's account of the hyperparameters and paths
            model, saved_hyperparams = manager.setup_experiment()  # type: ignore[misc]
        hyperparams = recorded_hyperparams(manager, saved_hyperparams)
        eval_env = manager.create_envs(manager.n_eval_envs, eval_env=True)
        run_dir = Path(checkpointing["run_dir"]) if checkpointing else None
        if run_dir is not None:
            found = checkpoint.latest(
                run_dir, checkpoint_spec(run), run.timesteps, log=lambda message: print(f"  {label}: {message}", flush=True)
            )
            if found is not None:
                changed = changed_entry(found.hyperparams, hyperparams)
                if changed:
                    raise EntryChanged(
                        f"the checkpoints in {run_dir} were trained with another YAML entry: {changed}; "
                        "delete them to train this run from step 0 with the entry it has now, or "
                        "use another --checkpoint-dir"
                    )
                if found.hyperparams is None:
                    print(
                        f"  {label}: {found.folder} records no hyperparameters (an older version made it): "
                        "resumed without checking them against the entry",
                        flush=True,
                    )
                model = _resume(model, found, eval_env)
                curve, resumed_from = found.curve, [*found.resumed_from, found.num_timesteps]
                budgets = list(found.budgets or [found.run["timesteps"]])
                if budgets[-1] != run.timesteps:
                    budgets.append(run.timesteps)
                earlier = found.elapsed
                start -= earlier  # the curve's wall-clock times go on from the checkpoint's
                print(f"  {label}: resuming at {found.num_timesteps}/{run.timesteps} steps from {found.folder}", flush=True)

        def save_checkpoint() -> None:
            assert run_dir is not None
            checkpoint.save(
                run_dir, model, eval_env, run.as_dict(), curve, resumed_from, time.time() - start, hyperparams, budgets
            )

        class Record(BaseCallback):
            """After each evaluation: append it to the curve and print a progress line."""

            def _on_step(self) -> bool:
                evaluation = self.parent
                curve.append(
                    _point(evaluation.num_timesteps, evaluation.evaluations_results[-1], start, evaluation.terms.take())
                )
                _print_point(label, curve[-1], run.timesteps)
                return True

        evaluation = run_evaluation(run, manager, eval_env, log_folder, Record())
        evaluation.n_calls = model.num_timesteps // manager.n_envs  # a resumed run keeps its evaluation schedule
        callbacks = [*manager.callbacks, evaluation]
        if run_dir is not None:
            callbacks.append(CheckpointEvery(checkpointing["every"], save_checkpoint, model.num_timesteps))
        # SIGTERM (from the runner, which forwards its SIGTERM and Ctrl-C) ends training at the next step
        with stop_on_signals(signal.SIGTERM, request=lifetime.WORKER_STOP) as request:
            if model.num_timesteps < run.timesteps:
                model.learn(
                    run.timesteps - model.num_timesteps,
                    callback=[*callbacks, StopTrainingOnRequest(request)],
                    reset_num_timesteps=not resumed_from,
                )
            if request:
                where = ""
                if run_dir is not None:
                    save_checkpoint()
                    where = f"; its checkpoint continues it when the same command is re-run ({run_dir})"
                raise TrainingStopped(f"stopped by {request.signal} at {model.num_timesteps}/{run.timesteps} steps{where}")
        if not curve or curve[-1]["timesteps"] != model.num_timesteps:
            evaluation.eval_freq, evaluation.n_calls = 1, 0  # one more evaluation, of the final policy
            evaluation.num_timesteps = model.num_timesteps
            evaluation.on_step()
        if run_dir is not None:
            save_checkpoint()  # the final state: a later, larger --timesteps continues from here
        model.get_env().close()
        eval_env.close()
    return curve, hyperparams, resumed_from, earlier, budgets


def _resume(model: Any, found: checkpoint.Checkpoint, eval_env: Any) -> Any:
    """
    The model of a checkpoint, on the envs rl_zoo3 built for this run, with its replay buffer, ``VecNormalize``
    statistics and random states.
    """
    env = model.get_env()
    normalize = model.get_vec_normalize_env()  # not always the outermost wrapper: integer actions wrap it
    if found.vecnormalize is not None:
        if normalize is None:
            raise checkpoint.InvalidCheckpoint(f"{found.folder}: has VecNormalize statistics, the run has none")
        # The statistics go into the run's own VecNormalize; its settings are the entry's (checked against the
        # checkpoint's hyperparameters before this)
        saved = VecNormalize.load(str(found.vecnormalize), normalize.venv)
        normalize.obs_rms, normalize.ret_rms = saved.obs_rms, saved.ret_rms
    elif normalize is not None:
        raise checkpoint.InvalidCheckpoint(f"{found.folder}: has no VecNormalize statistics, the run normalizes")
    resumed = type(model).load(found.model, env=env, device=model.device)
    if found.replay_buffer is not None:
        resumed.load_replay_buffer(found.replay_buffer)
        end_stored_episodes(resumed.replay_buffer)  # learn() starts a new episode: no n-step return runs across
    checkpoint.restore_rng_states(found.rng_states(), resumed.get_env(), eval_env)
    resumed._last_obs = None  # learn() starts a new episode (the one in flight at the checkpoint is not saved)
    return resumed


def _evaluate_baseline(run: Run, start: float, label: str) -> list[dict[str, Any]]:
    env_kwargs = dict(run.eval_env_kwargs)
    if run.algo == "dss":
        env_kwargs["dss_control"] = True
    eval_env = make_vec_env(run.env, n_envs=1, seed=run.seed, env_kwargs=env_kwargs)
    if run.algo == "oracle":
        from sb3_intsac.envs.powergym.oracle import GreedyOracle

        trial = gym.make(run.env, **env_kwargs).unwrapped  # times a few steps without drawing from eval_env's days
        trial.reset()
        seconds = GreedyOracle(trial).estimate_seconds(run.eval_episodes, limit_s=ORACLE_HOURS * 3600)
        trial.close()
        print(f"  {label}: searching {run.eval_episodes} days, about {seconds / 60:.0f} min", flush=True)
        policy: Any = GreedyOracle(eval_env.envs[0].unwrapped)
    else:
        policy = RandomPolicy(eval_env.action_space, run.seed)  # with dss_control the env ignores the action
    terms = EpisodeTerms()
    said = [time.time()]
    # SIGTERM (forwarded by the runner) ends the evaluation after the env step in progress (an oracle's hour): a
    # baseline keeps no checkpoint, so a stopped one is evaluated from its start when the command is re-run
    with stop_on_signals(signal.SIGTERM, request=lifetime.WORKER_STOP) as request:

        def step_done(locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
            terms(locals_, globals_)
            now = time.time()
            if now - said[0] >= PROGRESS_S:  # the oracle on 8500Node searches an hour for minutes
                said[0] = now
                episode, step = int(locals_["episode_counts"][locals_["i"]]), int(locals_["current_lengths"][locals_["i"]])
                print(f"  {label}: episode {episode + 1}/{run.eval_episodes}, step {step} ({now - start:.0f} s)", flush=True)
            if request:
                raise TrainingStopped(
                    f"stopped by {request.signal} during its evaluation; it is evaluated again "
                    "from its start when the same command is re-run"
                )

        try:
            returns, _ = evaluate_policy(
                policy, eval_env, n_eval_episodes=run.eval_episodes, return_episode_rewards=True, callback=step_done
            )
        finally:
            eval_env.close()
    point = _point(0, returns, start, terms.take())
    _print_point(label, point, 0)
    return [point]


class RandomPolicy:
    """
    Uniform random actions, with the ``predict()`` of an SB3 model (for ``evaluate_policy``).

    :param action_space: the (vectorized env's) action space
    :param seed: seed of the action space's sampler
    """

    def __init__(self, action_space, seed: int) -> None:
        self.action_space = action_space
        self.action_space.seed(seed)

    def predict(self, observation, state=None, episode_start=None, deterministic: bool = False):
        """One uniform action per env of the batch ``observation``; the state is passed through."""
        return np.stack([self.action_space.sample() for _ in range(len(observation))]), state


def _point(timesteps: int, returns: Iterable[float], start: float, terms: dict[str, float]) -> dict[str, Any]:
    returns = [float(value) for value in returns]
    return dict(
        timesteps=int(timesteps),
        mean=float(np.mean(returns)),
        std=float(np.std(returns)),
        wall=time.time() - start,
        returns=returns,
        terms=terms,
    )


def _print_point(label: str, point: dict[str, Any], timesteps: int) -> None:
    budget = f"{point['timesteps']}/{timesteps} steps" if timesteps else "evaluation"
    print(f"  {label}: {budget}, return {point['mean']:.2f} +- {point['std']:.2f} ({point['wall']:.0f} s)", flush=True)


def versions() -> dict[str, str]:
    """Versions of Python and of the packages a run depends on (those installed)."""
    found = {"python": platform.python_version()}
    for package in (
        "sb3-intsac",
        "stable-baselines3",
        "rl_zoo3",
        "torch",
        "gymnasium",
        "numpy",
        "dss-python",
        "pybullet",
        "pybullet_envs_gymnasium",
        "ray",
    ):
        try:
            found[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            pass
    return found

"""
Compare integer SAC with continuous SAC (PyBullet) and with PPO and the standard baselines (PowerGym).

Every run is built by the project's RL Zoo launcher code (:class:`sb3_intsac.zoo.IntegerExperimentManager`:
the same hyperparameter files, ``--n-bins`` logic, wrappers, normalization and seeding as
``python -m sb3_intsac.train``), trains for ``--timesteps`` env steps and evaluates the deterministic policy on
a separate eval env every ``--eval-freq`` steps (SB3's ``EvalCallback``) and once more at the end. Each run's
curve (timesteps, mean return, std, wall time), its full configuration, the versions and the seed go to its own
JSON file, written atomically. Re-running the same command skips finished runs and redoes unfinished, corrupt or
half-written ones. Every ``--checkpoint-every`` env steps (and at its end) a run saves its state
(``benchmarks._checkpoint``: model and optimizers, replay buffer, ``VecNormalize`` statistics, random states, the
curve so far) under ``--checkpoint-dir``; re-running the command continues an unfinished run from its last
checkpoint ("resuming ... at 180000/300000 steps"), so a killed sweep loses at most the steps since each run's last
checkpoint, and a larger ``--timesteps`` extends finished runs from their final checkpoint. The result file records
where a run was resumed (``resumed_from``). A run that another runner is training (on the same
``--checkpoint-dir``) is left to it: this runner skips it, says so, and counts it neither finished nor failed. A
finished result or a checkpoint that records other hyperparameters than the run's YAML entry gives now (the entry
was edited since) is not taken for the run: the folder is refused, or the run fails with :class:`EntryChanged`. At
the end the report (``benchmarks.report``: figure, table, CSV) is written into the results folder and the table
printed.

    python -m benchmarks.compare --preset quick --seeds 5 --out results/quick
    python -m benchmarks.compare --preset powergym --envs PowerGym-13Bus-v0 --seeds 3 --timesteps 20000
    python -m benchmarks.compare --preset bullet --ray-address auto      # the runs as tasks of a Ray cluster
    python -m benchmarks.compare --preset bullet --envs HopperBulletEnv-v0 --algos sac --seeds 1 --first-seed 2 \
        --timesteps 200000                                                # seed 2 alone, grown from its checkpoint
    python -m benchmarks.compare --envs PowerGym-13Bus-v0 --algos intsac --env-kwargs max_tap_change=2 \
        --out results/tap2                                                # an env setting, in its own folder

``--params KEY=VALUE ...`` overrides keys of every learner's YAML entry, as the launcher's ``-params`` does
(``--params ent_coef="'auto_0.01'"``; checked like the entry, so a key a learner does not take is refused before
anything starts); like ``--env-kwargs`` they are part of each run's specification, so such a variant belongs in
its own ``--out`` folder.

``--entry FILE`` gives the learner its YAML entry from FILE (``{env id: entry}``, the launcher's ``-conf``
format, as ``benchmarks.tune`` writes one per trial) instead of from ``hyperparams/<algo>.yml``: for scoring a
tuning study's trials at a run's full budget (with ``--eval-days validation``). It takes one learning algorithm
(the baselines need no entry) and must hold an entry for every env; ``--params`` still override it. The entry is
part of each run's specification (and recorded in its result file), so such runs belong in their own ``--out``
folder.

``--eval-days validation`` (PowerGym) trains on the fit days and evaluates on the validation days, the splits
``benchmarks.tune`` scores its trials on, instead of training on the training days and evaluating on the test
days: for choosing between entries at a run's full budget without looking at the test days. The days are part of
each run's specification (``env_kwargs``, ``eval_env_kwargs``), so such runs belong in their own ``--out``
folder; ``--env-kwargs`` cannot set ``load_profiles``.

``--env-kwargs KEY=VALUE ...`` passes keyword arguments to every env of the sweep, training and evaluation
alike (values are Python literals: ``2``, ``True``, ``'fit'``); they are part of each run's specification, so a
variant belongs in its own ``--out`` folder (``benchmarks.variants`` compares such folders). Each evaluation
also records, per numeric entry of the env's step ``info``, its sum over an episode, averaged over the
evaluation's episodes (the curve's ``terms``; for PowerGym the reward's terms: ``ctrl_reward``, ``vol_reward``,
``power_loss_ratio``, ...).

Algorithms: ``sac`` (continuous SAC), ``intsac`` (integer SAC; on a Box env the grid of the YAML entry, else
17), ``intsac-d<N>`` (integer SAC on an N-point grid), ``intsac-gr<R>`` / ``intsac-d<N>-gr<R>`` (integer SAC
whose straight-through gradient is averaged over R Gumbel draws given the sampled integers, Gumbel-Rao; R=1 is
plain STGS); the same names for TQC and CrossQ, sb3-contrib's SAC descendants (``tqc`` and ``crossq``
continuous, ``inttqc``, ``inttqc-d<N>``, ``intcrossq``, ``intcrossq-d<N>``, ... integer); ``ppo`` /
``ppo-d<N>`` (PPO; on a Box env through ``Discretize``), ``dqn`` (SB3's DQN with rl_zoo3's entries; Discrete
actions only), ``random`` (uniform random actions), ``dss`` (PowerGym only: OpenDSS's own controllers,
``dss_control=True``) and ``oracle`` (PowerGym only: the upper reference, a search of each hour's action with the
simulator as its model, :mod:`sb3_intsac.envs.powergym.oracle`; it refuses a feeder it would search for longer than
:data:`ORACLE_HOURS` hours). An integer algorithm's name may end in ``-cat`` or ``-ord``: its critic sees every integer
dimension's one-hot (categorical) or the integer itself (ordinal); without it, the action space's default.
``random``, ``dss`` and ``oracle`` do not learn: they are evaluated once, at step 0.

Runs in parallel: a local process pool of ``--workers`` processes (default: the number of cores), one torch
thread each; with ``--ray-address ADDR`` (``auto`` for the cluster this machine belongs to, ``local`` for a
fresh local instance) the runs are Ray tasks of one CPU each and the results come back to ``--out``
(``pip install "sb3-intsac[ray]"``; the cluster's nodes need ``sb3-intsac`` with the env extras installed).
"""

import argparse
import ast
import contextlib
import datetime
import importlib.metadata
import io
import json
import os
import platform
import re
import signal
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path
from typing import Any

from benchmarks import _checkpoint, _lifetime, _results
from benchmarks._algos import (  # noqa: F401 (the grammar and presets, also read from here)
    BASELINES,
    BULLET_ENVS,
    EVAL_DAYS,
    POWERGYM_BASELINES,
    POWERGYM_ENVS,
    PRESETS,
    SAC_ALGOS,
    Algo,
    Group,
    Preset,
    Run,
    env_settings,
    gumbel_rao_twin,
    is_powergym,
    parse_algo,
)
from benchmarks._results import InvalidResult, read_result, result_path, write_atomic
from sb3_intsac.stopping import TrainingStopped

ORACLE_HOURS = 3.0  # the longest search the oracle baseline may take for one run's evaluation (its estimate first)

# ---------------------------------------------------------------------------------------------------------------
# One run (executed in a worker process or a Ray task)


def run_one(run: Run) -> dict[str, Any]:
    """
    Train and evaluate one run (or evaluate a baseline) and return its result.

    :param run: the run's specification (see :func:`make_runs`)
    :return: ``curve``, ``hyperparams``, ``resumed_from`` (the steps at which the run continued from a checkpoint),
        ``wall_time`` (over all legs of a resumed run, up to the checkpoints they continued from), ``cpu_time`` (of
        this leg), ``versions`` and ``machine``; the runner adds the rest of the result file
    """
    with _lifetime.worker_run():
        return _run_one(run)


def _run_one(run: Run) -> dict[str, Any]:
    if _lifetime.WORKER_STOP:  # queued in the pool when the sweep was stopped
        raise TrainingStopped(f"not started: the sweep was stopped by {_lifetime.WORKER_STOP.signal}")
    import torch

    torch.set_num_threads(1)
    from sb3_intsac import zoo

    zoo.register_algorithm()
    zoo.import_env_packages()
    start, cpu_start = time.time(), time.process_time()
    label = run.label
    resumed_from: list[int] = []
    budgets = [run.timesteps]
    if run.algo in BASELINES:
        curve, hyperparams = _evaluate_baseline(run, start, label), {}
    else:
        claim = _checkpoint.claim(Path(run.checkpoint["run_dir"])) if run.checkpoint else contextlib.nullcontext()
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


def extension(budgets: list[int], hyperparams: dict[str, Any]) -> dict[str, Any] | None:
    """
    What a run extended to a larger budget is, said plainly; None for a run trained to one budget.

    rl_zoo3 runs a schedule (``learning_rate: lin_7.3e-4``) over the budget of ``learn``: an extended run goes on
    with the larger budget, so at each extension its schedule jumps back up (to ``1 - steps / new budget`` of its
    start), and its curve is not that of one run of the larger budget. Without schedules it is such a run.

    :param budgets: the budget of each leg, in order
    :param hyperparams: its recorded hyperparameters
    :return: ``budgets``, ``schedules`` (the entry's, :func:`sb3_intsac.zoo.schedules`) and ``note``
    """
    if len(budgets) < 2:
        return None
    from sb3_intsac.zoo import schedules

    steps = " then ".join(str(budget) for budget in budgets)
    found = schedules(hyperparams)
    if found:
        named = ", ".join(f"{key} {value}" for key, value in found.items())
        note = (f"extended, not one run of {budgets[-1]} steps: trained to {steps} steps, its schedules ({named}) "
                "running over each budget in turn and jumping back up at each extension")
    else:
        note = f"extended: trained to {steps} steps; it has no schedule, so it is as one run of {budgets[-1]} steps"
    return dict(budgets=budgets, schedules=found, note=note)


def _train(
    run: Run, start: float, label: str
) -> tuple[list[dict[str, Any]], dict[str, Any], list[int], float, list[int]]:
    """
    Train one run, from its last checkpoint where there is one, and evaluate it along the way.

    :return: the curve, the hyperparameters, the steps it was resumed at, the wall-clock seconds of its earlier
        legs (0 for a run that started from step 0), and the budget of each leg (more than one for an extension)
    """
    from stable_baselines3.common.callbacks import BaseCallback

    from benchmarks._zoo import CheckpointEvery, TermsEvalCallback
    from sb3_intsac.stopping import StopTrainingOnRequest, stop_on_signals

    curve: list[dict[str, Any]] = []
    resumed_from: list[int] = []
    budgets = [run.timesteps]
    earlier = 0.0
    checkpointing = run.checkpoint
    with tempfile.TemporaryDirectory(prefix="sb3_intsac_benchmark_") as log_folder:
        manager = _experiment_manager(run, log_folder)
        with contextlib.redirect_stdout(io.StringIO()):  # rl_zoo3's account of the hyperparameters and paths
            model, saved_hyperparams = manager.setup_experiment()  # type: ignore[misc]
        hyperparams = _recorded_hyperparams(manager, saved_hyperparams)
        eval_env = manager.create_envs(manager.n_eval_envs, eval_env=True)
        run_dir = Path(checkpointing["run_dir"]) if checkpointing else None
        if run_dir is not None:
            found = _checkpoint.latest(run_dir, checkpoint_spec(run), run.timesteps,
                                       log=lambda message: print(f"  {label}: {message}", flush=True))
            if found is not None:
                changed = changed_entry(found.hyperparams, hyperparams)
                if changed:
                    raise EntryChanged(f"the checkpoints in {run_dir} were trained with another YAML entry: {changed}; "
                                       "delete them to train this run from step 0 with the entry it has now, or "
                                       "use another --checkpoint-dir")
                if found.hyperparams is None:
                    print(f"  {label}: {found.folder} records no hyperparameters (an older version made it): "
                          "resumed without checking them against the entry", flush=True)
                model = _resume(model, found, eval_env)
                curve, resumed_from = found.curve, [*found.resumed_from, found.num_timesteps]
                budgets = list(found.budgets or [found.run["timesteps"]])
                if budgets[-1] != run.timesteps:
                    budgets.append(run.timesteps)
                earlier = found.elapsed
                start -= earlier  # the curve's wall-clock times go on from the checkpoint's
                print(f"  {label}: resuming at {found.num_timesteps}/{run.timesteps} steps from {found.folder}",
                      flush=True)

        def save_checkpoint() -> None:
            assert run_dir is not None
            _checkpoint.save(run_dir, model, eval_env, run.as_dict(), curve, resumed_from, time.time() - start,
                             hyperparams, budgets)

        class Record(BaseCallback):
            """After each evaluation: append it to the curve and print a progress line."""

            def _on_step(self) -> bool:
                evaluation = self.parent
                curve.append(_point(evaluation.num_timesteps, evaluation.evaluations_results[-1], start,
                                    evaluation.terms.take()))
                _print_point(label, curve[-1], run.timesteps)
                return True

        evaluation = TermsEvalCallback(
            eval_env,
            n_eval_episodes=run.eval_episodes,
            eval_freq=max(run.eval_freq // manager.n_envs, 1),
            log_path=os.path.join(log_folder, "evaluations"),
            deterministic=manager.deterministic_eval,
            callback_after_eval=Record(),
            verbose=0,
        )
        evaluation.n_calls = model.num_timesteps // manager.n_envs  # a resumed run keeps its evaluation schedule
        callbacks = [*manager.callbacks, evaluation]
        if run_dir is not None:
            callbacks.append(CheckpointEvery(checkpointing["every"], save_checkpoint, model.num_timesteps))
        # SIGTERM (from the runner, which forwards its SIGTERM and Ctrl-C) ends training at the next step
        with stop_on_signals(signal.SIGTERM, request=_lifetime.WORKER_STOP) as request:
            if model.num_timesteps < run.timesteps:
                model.learn(run.timesteps - model.num_timesteps, callback=[*callbacks, StopTrainingOnRequest(request)],
                            reset_num_timesteps=not resumed_from)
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


def _experiment_manager(run: Run, log_folder: str) -> Any:
    """The RL Zoo experiment manager that builds a run (its YAML entry, ``--params``, wrappers, envs, seed)."""
    from benchmarks._zoo import BenchmarkExperimentManager

    algo = parse_algo(run.algo)
    config = None
    if run.entry is not None:  # rl_zoo3's -conf: a file of {env id: entry}, in the run's own (temporary) folder
        import yaml

        config = os.path.join(log_folder, "entry.yml")
        with open(config, "w") as file:
            yaml.safe_dump({run.env: run.entry}, file, sort_keys=False)
    return BenchmarkExperimentManager(
        argparse.Namespace(algo=algo.zoo, env=run.env, seed=run.seed, n_bins=algo.n_bins, categorical=algo.categorical),
        algo.zoo,
        run.env,
        log_folder,
        config=config,
        n_timesteps=run.timesteps,
        eval_freq=-1,  # the runner's own EvalCallback, on the env rl_zoo3 builds for evaluation
        seed=run.seed,
        hyperparams=dict(run.params),
        env_kwargs=dict(run.env_kwargs),
        eval_env_kwargs=dict(run.eval_env_kwargs),
        verbose=0,
        update_to_data=run.update_to_data,
        gumbel_rao_samples=algo.gumbel_rao_samples,
    )


def _recorded_hyperparams(manager: Any, saved_hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameters as a result file and a checkpoint record them: rl_zoo3's, then the runner's changes."""
    return json.loads(json.dumps({**saved_hyperparams, **manager.record}, default=str))


def entry_hyperparams(run: Run) -> dict[str, Any]:
    """
    The hyperparameters a run gets now: its YAML entry (``hyperparams/*.yml``) with ``--params`` and the runner's
    changes, as its result file and its checkpoints record them (``hyperparams``); none for a baseline.

    A finished result or a checkpoint that records others was made with an entry edited since, so it is not this
    run's (:func:`plan` refuses the result, :func:`_train` the checkpoint).

    :param run: the run's specification
    """
    if run.algo in BASELINES:
        return {}
    with tempfile.TemporaryDirectory(prefix="sb3_intsac_benchmark_") as log_folder, \
            contextlib.redirect_stdout(io.StringIO()):  # rl_zoo3 says where it reads the entry from
        manager = _experiment_manager(run, log_folder)
        _, saved_hyperparams = manager.read_hyperparameters()
    return _recorded_hyperparams(manager, saved_hyperparams)


class EntryChanged(ValueError):
    """A run's checkpoint was trained with other hyperparameters than its YAML entry gives now."""


def changed_entry(recorded: dict[str, Any] | None, now: dict[str, Any]) -> str | None:
    """
    How the hyperparameters a result or checkpoint recorded differ from those the run gets now.

    Not the entry's ``n_timesteps``: the runner's ``--timesteps`` is the budget.

    :param recorded: its ``hyperparams``; None where it recorded none (made by an older version)
    :param now: :func:`entry_hyperparams`
    :return: the keys that differ, as ``key <recorded> (now <now>)``; None when none does, or none were recorded
    """
    if recorded is None:
        return None
    before, after = ({key: value for key, value in record.items() if key != "n_timesteps"}
                     for record in (recorded, now))
    return _differences(before, after, "now") or None


def checkpoint_spec(run: Run) -> dict[str, Any]:
    """What a run's checkpoint must match: its specification without the budget (which may grow)."""
    return {key: value for key, value in spec_key(run).items() if key != "timesteps"}


def _resume(model: Any, found: "_checkpoint.Checkpoint", eval_env: Any) -> Any:
    """
    The model of a checkpoint, on the envs rl_zoo3 built for this run, with its replay buffer, ``VecNormalize``
    statistics and random states.
    """
    from stable_baselines3.common.vec_env import VecNormalize

    from sb3_intsac.buffers import end_stored_episodes

    env = model.get_env()
    normalize = model.get_vec_normalize_env()  # not always the outermost wrapper: integer actions wrap it
    if found.vecnormalize is not None:
        if normalize is None:
            raise _checkpoint.InvalidCheckpoint(f"{found.folder}: has VecNormalize statistics, the run has none")
        # The statistics go into the run's own VecNormalize; its settings are the entry's (checked against the
        # checkpoint's hyperparameters before this)
        saved = VecNormalize.load(str(found.vecnormalize), normalize.venv)
        normalize.obs_rms, normalize.ret_rms = saved.obs_rms, saved.ret_rms
    elif normalize is not None:
        raise _checkpoint.InvalidCheckpoint(f"{found.folder}: has no VecNormalize statistics, the run normalizes")
    resumed = type(model).load(found.model, env=env, device=model.device)
    if found.replay_buffer is not None:
        resumed.load_replay_buffer(found.replay_buffer)
        end_stored_episodes(resumed.replay_buffer)  # learn() starts a new episode: no n-step return runs across
    _checkpoint.restore_rng_states(found.rng_states(), resumed.get_env(), eval_env)
    resumed._last_obs = None  # learn() starts a new episode (the one in flight at the checkpoint is not saved)
    return resumed


def _evaluate_baseline(run: Run, start: float, label: str) -> list[dict[str, Any]]:
    import gymnasium as gym
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.evaluation import evaluate_policy

    from benchmarks._zoo import EpisodeTerms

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
    returns, _ = evaluate_policy(policy, eval_env, n_eval_episodes=run.eval_episodes, return_episode_rewards=True,
                                 callback=terms)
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
        import numpy as np

        return np.stack([self.action_space.sample() for _ in range(len(observation))]), state


def _point(timesteps: int, returns: Iterable[float], start: float, terms: dict[str, float]) -> dict[str, Any]:
    import numpy as np

    returns = [float(value) for value in returns]
    return dict(timesteps=int(timesteps), mean=float(np.mean(returns)), std=float(np.std(returns)),
                wall=time.time() - start, returns=returns, terms=terms)


def _print_point(label: str, point: dict[str, Any], timesteps: int) -> None:
    budget = f"{point['timesteps']}/{timesteps} steps" if timesteps else "evaluation"
    print(f"  {label}: {budget}, return {point['mean']:.2f} +- {point['std']:.2f} ({point['wall']:.0f} s)", flush=True)


def versions() -> dict[str, str]:
    """Versions of Python and of the packages a run depends on (those installed)."""
    found = {"python": platform.python_version()}
    for package in ("sb3-intsac", "stable-baselines3", "rl_zoo3", "torch", "gymnasium", "numpy", "dss-python",
                    "pybullet", "pybullet_envs_gymnasium", "ray"):
        try:
            found[package] = importlib.metadata.version(package)
        except importlib.metadata.PackageNotFoundError:
            pass
    return found


# ---------------------------------------------------------------------------------------------------------------
# The sweep


def make_runs(args: argparse.Namespace) -> list[Run]:
    """
    The specification of every run of the command line, preset and overrides applied.

    :param args: the parsed command line
    :return: one dict per run (env, algo, seed, budget, env kwargs, update-to-data ratio), in a stable order
    :raise ValueError: an unknown env or algorithm, an algorithm that does not fit the env, a bad budget
    """
    preset = PRESETS[args.preset]
    seeds = preset.seeds if args.seeds is None else args.seeds
    if seeds < 1:
        raise ValueError("--seeds must be at least 1")
    if args.first_seed < 0:
        raise ValueError(f"--first-seed must be at least 0, not {args.first_seed}")
    envs = args.envs or [env for group in preset.groups for env in group.envs]
    runs = []
    for env_id in envs:
        group = next((group for group in preset.groups if env_id in group.envs), None)
        algos = args.algos or (group.algos if group else None)
        if algos is None:
            raise ValueError(f"{env_id} is not in preset {args.preset!r}: give --algos for it")
        defaults = group or preset.groups[0]
        timesteps = args.timesteps or defaults.timesteps
        eval_freq = args.eval_freq or min(defaults.eval_freq, timesteps)
        eval_episodes = args.eval_episodes or defaults.eval_episodes
        if min(timesteps, eval_freq, eval_episodes) < 1:
            raise ValueError("--timesteps, --eval-freq and --eval-episodes must be positive")
        env_kwargs, eval_env_kwargs = env_settings(env_id, args.eval_days)
        env_kwargs, eval_env_kwargs = {**env_kwargs, **args.env_kwargs}, {**eval_env_kwargs, **args.env_kwargs}
        for algo in algos:
            zoo_algo = parse_algo(algo).zoo
            for seed in range(args.first_seed, args.first_seed + seeds):
                runs.append(Run(
                    preset=args.preset, env=env_id, algo=algo, seed=seed, timesteps=timesteps, eval_freq=eval_freq,
                    eval_episodes=eval_episodes, env_kwargs=env_kwargs, eval_env_kwargs=eval_env_kwargs,
                    update_to_data=args.update_to_data if zoo_algo in SAC_ALGOS else None,
                    params=dict(args.params) if algo not in BASELINES else {},
                    entry=None if args.entry is None or algo in BASELINES else given_entry(args.entry, env_id),
                ))
    learners = sorted({run.algo for run in runs if run.algo not in BASELINES})
    if args.entry is not None and len(learners) != 1:
        raise ValueError(f"--entry {args.entry} is the entry of one learning algorithm; the sweep has "
                         f"{', '.join(learners) or 'none'}")
    _check_runs(runs)
    return runs


def given_entry(path: Path, env_id: str) -> dict[str, Any]:
    """
    The YAML entry of ``env_id`` in an ``--entry`` file (``{env id: entry}``, the launcher's ``-conf`` format).

    :raise ValueError: a file that cannot be read, is no such mapping, or has no entry for the env
    """
    import yaml

    try:
        entries = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ValueError(f"--entry {path}: cannot read it ({error})") from error
    if not isinstance(entries, dict) or not all(isinstance(entry, dict) for entry in entries.values()):
        raise ValueError(f"--entry {path}: not a YAML mapping of env ids to entries (what benchmarks.tune writes)")
    if env_id not in entries:
        raise ValueError(f"--entry {path} has no entry for {env_id} (it has {', '.join(map(str, entries)) or 'none'})")
    return json.loads(json.dumps(entries[env_id]))  # as a result file records it


def _check_runs(runs: list[Run]) -> None:
    """Every env is registered and every algorithm fits its env's action space, before anything starts."""
    import gymnasium as gym
    from gymnasium import spaces

    from sb3_intsac import zoo

    zoo.import_env_packages()
    zoo.register_algorithm()
    action_spaces: dict[str, spaces.Space] = {}
    for run in runs:
        env_id, algo = run.env, run.algo
        if run.params or run.entry is not None:  # checked as the launcher checks an entry
            source = "--params" if run.entry is None else f"--entry ({env_id}, with --params)"
            # --params alone: on an entry that has the keys every entry has
            entry = {"policy": "MlpPolicy", "n_timesteps": run.timesteps} if run.entry is None else run.entry
            try:
                zoo.check_entry({**entry, **run.params}, parse_algo(algo).zoo)
            except zoo.HyperparameterError as error:
                raise ValueError(f"{source} for {algo}: {error}") from error
        if env_id not in action_spaces:
            if env_id not in gym.registry:
                raise ValueError(f"unknown environment {env_id!r} (is its package installed?)")
            try:
                env = gym.make(env_id, **run.env_kwargs)
            except TypeError as error:  # a keyword the env does not take
                raise ValueError(f"{env_id} with env kwargs {run.env_kwargs}: {error}") from error
            action_spaces[env_id] = env.action_space
            env.close()
        is_box = isinstance(action_spaces[env_id], spaces.Box)
        if algo in POWERGYM_BASELINES and not is_powergym(env_id):
            what = "the upper reference" if algo == "oracle" else "OpenDSS's own controllers"
            raise ValueError(f"algorithm {algo!r} ({what}) is for PowerGym envs, not {env_id}")
        if algo == "sac" and not is_box:
            raise ValueError(f"algorithm 'sac' needs a Box action space; {env_id} has {action_spaces[env_id]}")
        if algo == "dqn" and not isinstance(action_spaces[env_id], spaces.Discrete):
            raise ValueError(f"algorithm 'dqn' (SB3's DQN) needs a Discrete action space; {env_id} has "
                             f"{action_spaces[env_id]}")
        if parse_algo(algo).n_bins is not None and not is_box:
            raise ValueError(f"algorithm {algo!r} discretizes a Box action space; {env_id} has none (use "
                             f"{re.sub(r'-d[0-9]+', '', algo)!r})")


def spec_key(run: Run | dict[str, Any]) -> dict[str, Any]:
    """
    The part of a run's specification that must match for a finished result to count: not the preset's name,
    nor where its checkpoints go.

    :param run: a run, or the ``run`` entry of a result file
    """
    entries = run.as_dict() if isinstance(run, Run) else run
    # no ``params`` / ``entry`` is the same as none given (result files written before them have no such key)
    return {key: value for key, value in entries.items()
            if key not in ("preset", "checkpoint") and not (key in ("params", "entry") and not value)}


def plan(runs: list[Run], results_dir: Path) -> tuple[list[Run], int]:
    """
    Which runs are left to do.

    A finished run with a smaller budget and otherwise the same specification is to do as well: it is extended
    (continued from its last checkpoint, where there is one).

    :param runs: every run of the sweep
    :param results_dir: the sweep's folder
    :return: the runs to do and the number already finished
    :raise ValueError: a finished result was made with another specification (another budget, say), or with other
        hyperparameters than the run's YAML entry gives now (:func:`entry_hyperparams`)
    """
    todo, done, mismatched = [], 0, []
    entries: dict[str, dict[str, Any]] = {}  # the seeds of a learner share its entry
    for run in runs:
        path = result_path(results_dir, run.env, run.algo, run.seed)
        if not path.exists():
            todo.append(run)
            continue
        try:
            result = read_result(path)
        except InvalidResult as error:
            print(f"invalid result, redoing the run: {error}", flush=True)
            todo.append(run)
            continue
        old, new = json.loads(json.dumps(spec_key(result["run"]))), json.loads(json.dumps(spec_key(run)))
        if run.algo not in BASELINES and {**old, "timesteps": None} == {**new, "timesteps": None}:
            entry = json.dumps({**new, "seed": None, "timesteps": None}, sort_keys=True)
            if entry not in entries:
                entries[entry] = entry_hyperparams(run)
            changed = changed_entry(result.get("hyperparams"), entries[entry])
            if changed:
                mismatched.append(f"  {path}: made with another YAML entry (commit {result.get('git_commit')}): "
                                  f"{changed}")
                continue
        if old == new:
            done += 1
        elif ({**old, "timesteps": None} == {**new, "timesteps": None} and old["timesteps"] < new["timesteps"]
              and run.algo not in BASELINES):
            found = extension([old["timesteps"], new["timesteps"]], result.get("hyperparams") or {})
            caveat = f" ({found['note']})" if found and found["schedules"] else ""
            print(f"extending {path} from {old['timesteps']} to {new['timesteps']} steps{caveat}", flush=True)
            todo.append(run)
        else:
            mismatched.append(f"  {path}: {_differences(spec_key(result['run']), spec_key(run), 'asked')}")
    if mismatched:
        raise ValueError("finished runs were made with other settings; use another --out, or delete them to redo "
                         "them:\n" + "\n".join(mismatched))
    return todo, done


def _differences(before: dict[str, Any], after: dict[str, Any], word: str) -> str:
    """The keys on which two records differ, as ``key <before> (<word> <after>)``."""
    keys = sorted(set(before) | set(after))
    return ", ".join(f"{key} {before.get(key)!r} ({word} {after.get(key)!r})" for key in keys
                     if before.get(key) != after.get(key))


def finish(run: Run, output: dict[str, Any], results_dir: Path, command: list[str]) -> Path:
    """
    Write one finished run's result file (atomically).

    :param run: the run's specification
    :param output: what :func:`run_one` returned
    :param results_dir: the sweep's folder
    :param command: the command line of the sweep
    :return: the file's path
    """
    path = result_path(results_dir, run.env, run.algo, run.seed)
    write_atomic(path, dict(
        format=_results.FORMAT,
        status="done",
        preset=run.preset,
        run=run.as_dict(),
        **output,
        command=command,
        git_commit=_git_commit(),
        finished=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
    ))
    return path


def _git_commit() -> str | None:
    try:
        return subprocess.run(["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True,
                              cwd=Path(__file__).parent).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


Outcome = tuple[Run, dict[str, Any] | None, BaseException | None]


def execute_local(todo: list[Run], workers: int) -> Iterator[Outcome]:
    """
    Run ``todo`` on a local pool of ``workers`` fresh processes (one torch thread each).

    :param todo: the runs
    :param workers: the pool's size
    :return: ``(run, output, None)``, or ``(run, None, error)`` for a run that raised, as the runs finish
    """
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, ProcessPoolExecutor, wait

    from benchmarks.compare import run_one as task  # by module name, also when this file runs as __main__

    os.environ.setdefault("OMP_NUM_THREADS", "1")
    # a worker ends with the runner: a killed runner leaves no run training on (the re-run would train it twice)
    pool = ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"), initializer=_lifetime.start_worker,
                               initargs=(os.getpid(),))
    stopping: list[str] = []

    def stop(signum: int, frame: Any) -> None:
        """SIGTERM or Ctrl-C: each run in progress saves its checkpoint and ends; no other run starts."""
        name = signal.Signals(signum).name
        if not stopping:
            print(f"{name}: stopping; each run in progress saves its checkpoint and ends (again: at once)",
                  file=sys.stderr, flush=True)
        stopping.append(name)
        for child in multiprocessing.active_children():
            with contextlib.suppress(ProcessLookupError):
                os.kill(child.pid, signal.SIGTERM)  # type: ignore[arg-type]

    import threading

    previous = ({signum: signal.signal(signum, stop) for signum in (signal.SIGTERM, signal.SIGINT)}
                if threading.current_thread() is threading.main_thread() else {})  # handlers: main thread only
    try:
        pending = {pool.submit(task, run): run for run in todo}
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
    import benchmarks
    from benchmarks.compare import run_one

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


def sweep(args: argparse.Namespace, command: list[str]) -> int:
    """
    Run every unfinished run of the command line, write its result, show progress; then the report.

    :param args: the parsed command line
    :param command: the command line, recorded in every result file
    :return: the number of runs that failed or were stopped
    """
    folders = [("--out", args.out)] + ([("--checkpoint-dir", args.checkpoint_dir)] if args.checkpoint_every else [])
    for option, folder in folders:  # before any run: a run's result must have somewhere to go
        problem = unwritable_folder(folder)
        if problem:
            raise ValueError(f"argument {option}: {problem}")
    runs = make_runs(args)
    todo, done = plan(runs, args.out)
    for run in todo:
        run.checkpoint = None if not args.checkpoint_every else dict(
            every=args.checkpoint_every,
            run_dir=str(_checkpoint.run_checkpoint_dir(args.checkpoint_dir, checkpoint_spec(run))))
    print(f"{len(runs)} runs in {args.out}: {done} finished, {len(todo)} to do, on "
          f"{'Ray (' + args.ray_address + ')' if args.ray_address else f'{args.workers} local processes'}", flush=True)
    stamps = {run.label: _stamp(result_path(args.out, run.env, run.algo, run.seed)) for run in todo}
    failed = busy = 0
    steps_left, steps_done = sum(steps_trained_here(run) for run in todo), 0
    if todo:
        execute: Callable[..., Iterator] = (
            (lambda: execute_ray(todo, args.ray_address, args.workers)) if args.ray_address
            else (lambda: execute_local(todo, args.workers)))
        start = time.time()
        for count, (run, output, error) in enumerate(execute(), 1):
            steps_left -= steps_trained_here(run)
            if isinstance(error, _checkpoint.RunInProgress):  # not ours to run: neither done nor failed
                busy += 1
                print(f"[{count}/{len(todo)}] {run.label}: skipped: {error}", flush=True)
                continue
            if isinstance(error, TrainingStopped):  # by a signal: it continues from its checkpoint when re-run
                failed += 1
                print(f"[{count}/{len(todo)}] {run.label}: {error}", flush=True)
                continue
            if error is not None:  # report it, keep the others going
                failed += 1
                print(f"[{count}/{len(todo)}] {run.label} FAILED: "
                      f"{type(error).__name__}: {error}", flush=True)
                continue
            if finished_meanwhile(run, args.out, stamps[run.label]):  # by another runner on this folder
                print(f"[{count}/{len(todo)}] {run.label}: finished meanwhile by another process; its result is kept",
                      flush=True)
                continue
            path = finish(run, output, args.out, command)
            elapsed = time.time() - start
            steps_done += steps_trained_here(run, output)
            eta = (elapsed / steps_done * steps_left if steps_done  # by the env steps trained in this process
                   else elapsed / (count - busy) * (len(todo) - count))  # only baselines so far: by runs
            print(f"[{done + count}/{len(runs)}] {run.label}: final return "
                  f"{output['curve'][-1]['mean']:.2f} ({output['wall_time']:.0f} s) -> {path}; "
                  f"elapsed {_duration(elapsed)}, ETA {_duration(eta)}", flush=True)
    if busy:
        print(f"{busy} runs left to the other processes that are training them; re-run the command after they "
              "end to include them", flush=True)
    from benchmarks import report

    if (failed or busy) and not report.read_folders([args.out])[0]:  # nothing finished yet: no report to write
        print(f"no finished result in {args.out} yet: no report", flush=True)
        return failed
    table = report.write_report(args.out)
    print(table)
    return failed


def _stamp(path: Path) -> int | None:
    """A file's modification time (ns), None where there is none: whether it was written since."""
    try:
        return path.stat().st_mtime_ns
    except FileNotFoundError:
        return None


def finished_meanwhile(run: Run, results_dir: Path, stamp: int | None) -> bool:
    """
    Whether another process wrote this run's finished result since the sweep planned it (``stamp``, its file's
    :func:`_stamp` then): two runners on one folder, the other one first. Its file is then kept, not replaced.
    """
    path = result_path(results_dir, run.env, run.algo, run.seed)
    if _stamp(path) == stamp:
        return False
    try:
        result = read_result(path)
    except InvalidResult:  # gone again, or half written: this run's result replaces it
        return False
    return json.loads(json.dumps(spec_key(result["run"]))) == json.loads(json.dumps(spec_key(run)))


def steps_trained_here(run: Run, output: dict[str, Any] | None = None) -> int:
    """
    The env steps that ``run`` trains in this process: the progress lines' ETA counts work in these.

    :param run: the run
    :param output: its result (:func:`run_one`), or None for a run still to do (counted as trained from step 0,
        though it may resume from a checkpoint)
    :return: 0 for a baseline; else the run's budget less the step its last leg resumed at
    """
    if run.algo in BASELINES:
        return 0
    resumed_from = output["resumed_from"] if output else []
    return run.timesteps - (resumed_from[-1] if resumed_from else 0)


def _duration(seconds: float) -> str:
    minutes, seconds = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{seconds:02d}s"


def unwritable_folder(folder: Path) -> str | None:
    """
    Why results could not be written into ``folder`` (created if missing), or None when they can.

    :param folder: a results or checkpoint folder
    :return: the problem in words, or None
    """
    if folder.exists() and not folder.is_dir():
        return f"{folder} is a file, not a folder"
    try:
        folder.mkdir(parents=True, exist_ok=True)
        with tempfile.TemporaryFile(dir=folder):
            pass
    except OSError as error:
        return f"cannot write into {folder}: {error.strerror or error}"
    return None


def env_kwarg(text: str) -> tuple[str, Any]:
    """
    One ``--env-kwargs`` or ``--params`` item: ``KEY=VALUE`` with VALUE a Python literal (``2``, ``True``, ``None``,
    ``'fit'``, ``[0, 1]``); a VALUE that is no literal is kept as a string (``load_profiles=fit``).

    :raise argparse.ArgumentTypeError: without ``=`` or with a KEY that is not a Python identifier
    """
    key, equals, value = text.partition("=")
    if not equals or not key.isidentifier():
        raise argparse.ArgumentTypeError(f"expected KEY=VALUE with KEY a keyword argument name, got {text!r}")
    try:
        return key, ast.literal_eval(value)
    except (ValueError, SyntaxError):
        return key, value


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.compare", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--preset", choices=sorted(PRESETS), default="quick", help="the grid of runs (default quick)")
    parser.add_argument("--envs", nargs="+", help="env ids (default: the preset's)")
    parser.add_argument("--algos", nargs="+", help="algorithms (default: the preset's for each env)")
    parser.add_argument("--seeds", type=int, help="seeds 0..N-1 (default: the preset's)")
    parser.add_argument("--first-seed", type=int, default=0, metavar="K",
                        help="the first seed: --seeds N runs seeds K..K+N-1 (default 0); e.g. to grow one seed of a "
                             "campaign to a larger budget, or to share a campaign's seeds among machines")
    parser.add_argument("--timesteps", type=int, help="env steps per run (default: the preset's)")
    parser.add_argument("--eval-freq", type=int, help="env steps between evaluations (default: the preset's)")
    parser.add_argument("--eval-episodes", type=int, help="episodes per evaluation (default: the preset's)")
    parser.add_argument("--update-to-data", type=float, metavar="RATIO",
                        help="gradient steps per env step of every SAC variant (default: the YAML entry's, 1 for "
                             "the reference settings); e.g. 0.25 when compute-bound")
    parser.add_argument("--env-kwargs", type=env_kwarg, nargs="+", default=[], metavar="KEY=VALUE",
                        help="keyword arguments of every env, training and evaluation (VALUE a Python literal, "
                             "e.g. max_tap_change=2); put such a variant in its own --out folder")
    parser.add_argument("--eval-days", choices=EVAL_DAYS, default="test",
                        help="PowerGym: the days runs are evaluated on (default test, the final numbers); "
                             "validation trains on the fit days and evaluates on the validation days, the splits "
                             "of benchmarks.tune, to choose between entries without the test days")
    parser.add_argument("--params", type=env_kwarg, nargs="+", default=[], metavar="KEY=VALUE",
                        help="overrides of every learner's YAML entry (VALUE a Python literal, e.g. "
                             "ent_coef=\"'auto_0.01'\"); put such a variant in its own --out folder")
    parser.add_argument("--entry", type=Path, metavar="FILE",
                        help="the learner's YAML entries from FILE ({env id: entry}, as benchmarks.tune writes one "
                             "per trial) instead of hyperparams/<algo>.yml; one learning algorithm; put such runs "
                             "in their own --out folder")
    parser.add_argument("--out", type=Path, help="results folder (default logs/benchmarks/<preset>)")
    parser.add_argument("--checkpoint-every", type=int, default=_checkpoint.DEFAULT_EVERY, metavar="N",
                        help="save each run's state every N env steps, and at its end, so that re-running the "
                             f"command continues it (default {_checkpoint.DEFAULT_EVERY}; 0: no checkpoints)")
    parser.add_argument("--checkpoint-dir", type=Path, default=_checkpoint.default_checkpoint_dir(),
                        help="where checkpoints go (default: the user cache, "
                             f"{_checkpoint.default_checkpoint_dir()})")
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local processes (default: cores)")
    parser.add_argument("--ray-address", help="run on Ray: a cluster address, 'auto', or 'local'")
    args = parser.parse_args(argv)
    for option in ("env_kwargs", "params"):
        keys = [key for key, _ in getattr(args, option)]
        if len(set(keys)) < len(keys):
            parser.error(f"argument --{option.replace('_', '-')}: a key given twice in "
                         f"{' '.join(sys.argv[1:] if argv is None else argv)}")
        setattr(args, option, dict(getattr(args, option)))
    if "load_profiles" in args.env_kwargs:  # it would set the training and the evaluation days alike
        parser.error("argument --env-kwargs: load_profiles is set by --eval-days (training and evaluation days "
                     "differ); --env-kwargs would give both envs the same days")
    if args.out is None:
        args.out = Path("logs") / "benchmarks" / args.preset
    if args.workers < 1:
        parser.error("--workers must be at least 1")
    if args.update_to_data is not None and args.update_to_data <= 0:
        parser.error("--update-to-data must be positive")
    if args.checkpoint_every < 0:
        parser.error("--checkpoint-every must be 0 (no checkpoints) or positive")

    try:
        for algo in args.algos or ():
            parse_algo(algo)
    except ValueError as error:
        parser.error(f"argument --algos: {error}")
    return args


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.compare``."""
    args = parse_args(argv)
    try:
        failed = sweep(args, ["python", "-m", "benchmarks.compare", *(sys.argv[1:] if argv is None else argv)])
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    if failed:
        print(f"{failed} runs failed or were stopped; re-run the same command to redo them (a stopped run "
              "continues from its checkpoint)", file=sys.stderr)
        sys.exit(1)


if __name__ == "__main__":
    main()

"""
Compare integer SAC with continuous SAC (PyBullet) and with PPO and the standard baselines (PowerGym).

Every run is built by the project's RL Zoo launcher code (:class:`sb3_intsac.zoo.IntegerExperimentManager`:
the same hyperparameter files, ``--n-bins`` logic, wrappers, normalization and seeding as
``python -m sb3_intsac.train``), trains for ``--timesteps`` env steps and evaluates the deterministic policy on
a separate eval env every ``--eval-freq`` steps (SB3's ``EvalCallback``) and once more at the end. Each run's
curve (timesteps, mean return, std, wall time), its full configuration, the versions and the seed go to its own
JSON file, written atomically. Re-running the same command skips finished runs and redoes unfinished, corrupt or
half-written ones. Every ``--checkpoint-every`` env steps (and at its end) a run saves its state
(``benchmarks.runner.checkpoint``: model and optimizers, replay buffer, ``VecNormalize`` statistics, random states, the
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
import os
import re
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path

import gymnasium as gym
from gymnasium import spaces

from benchmarks import report
from benchmarks.runner import checkpoint, tables
from benchmarks.runner.algos import (
    BASELINES,
    EVAL_DAYS,
    POWERGYM_BASELINES,
    PRESETS,
    SAC_ALGOS,
    Run,
    env_settings,
    is_powergym,
    parse_algo,
)
from benchmarks.runner.bookkeeping import finish, finished_meanwhile, modified_ns, plan, steps_trained_here, unwritable_folder
from benchmarks.runner.execute import execute_local, execute_ray
from benchmarks.runner.results import result_path
from benchmarks.runner.spec import add_params_argument, checkpoint_spec, env_kwarg, given_entry
from sb3_intsac import zoo
from sb3_intsac.stopping import TrainingStopped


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
                runs.append(
                    Run(
                        preset=args.preset,
                        env=env_id,
                        algo=algo,
                        seed=seed,
                        timesteps=timesteps,
                        eval_freq=eval_freq,
                        eval_episodes=eval_episodes,
                        env_kwargs=env_kwargs,
                        eval_env_kwargs=eval_env_kwargs,
                        update_to_data=args.update_to_data if zoo_algo in SAC_ALGOS else None,
                        params=dict(args.params) if algo not in BASELINES else {},
                        entry=None if args.entry is None or algo in BASELINES else given_entry(args.entry, env_id),
                    )
                )
    learners = sorted({run.algo for run in runs if run.algo not in BASELINES})
    if args.entry is not None and len(learners) != 1:
        raise ValueError(
            f"--entry {args.entry} is the entry of one learning algorithm; the sweep has {', '.join(learners) or 'none'}"
        )
    _check_runs(runs)
    return runs


def _check_runs(runs: list[Run]) -> None:
    """Every env is registered and every algorithm fits its env's action space, before anything starts."""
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
            raise ValueError(
                f"algorithm 'dqn' (SB3's DQN) needs a Discrete action space; {env_id} has {action_spaces[env_id]}"
            )
        if parse_algo(algo).n_bins is not None and not is_box:
            raise ValueError(
                f"algorithm {algo!r} discretizes a Box action space; {env_id} has none (use {re.sub(r'-d[0-9]+', '', algo)!r})"
            )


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
        run.checkpoint = (
            None
            if not args.checkpoint_every
            else dict(
                every=args.checkpoint_every,
                run_dir=str(checkpoint.run_checkpoint_dir(args.checkpoint_dir, checkpoint_spec(run))),
            )
        )
    print(
        f"{len(runs)} runs in {args.out}: {done} finished, {len(todo)} to do, on "
        f"{'Ray (' + args.ray_address + ')' if args.ray_address else f'{args.workers} local processes'}",
        flush=True,
    )
    stamps = {run.label: modified_ns(result_path(args.out, run.env, run.algo, run.seed)) for run in todo}
    failed = busy = 0
    steps_left, steps_done = sum(steps_trained_here(run) for run in todo), 0
    if todo:
        execute: Callable[..., Iterator] = (
            (lambda: execute_ray(todo, args.ray_address, args.workers))
            if args.ray_address
            else (lambda: execute_local(todo, args.workers))
        )
        start = time.time()
        for count, (run, output, error) in enumerate(execute(), 1):
            steps_left -= steps_trained_here(run)
            if isinstance(error, checkpoint.RunInProgress):  # not ours to run: neither done nor failed
                busy += 1
                print(f"[{count}/{len(todo)}] {run.label}: skipped: {error}", flush=True)
                continue
            if isinstance(error, TrainingStopped):  # by a signal: it continues from its checkpoint when re-run
                failed += 1
                print(f"[{count}/{len(todo)}] {run.label}: {error}", flush=True)
                continue
            if error is not None:  # report it, keep the others going
                failed += 1
                print(f"[{count}/{len(todo)}] {run.label} FAILED: {type(error).__name__}: {error}", flush=True)
                continue
            if finished_meanwhile(run, args.out, stamps[run.label]):  # by another runner on this folder
                print(
                    f"[{count}/{len(todo)}] {run.label}: finished meanwhile by another process; its result is kept", flush=True
                )
                continue
            path = finish(run, output, args.out, command)
            elapsed = time.time() - start
            steps_done += steps_trained_here(run, output)
            eta = (
                elapsed / steps_done * steps_left
                if steps_done  # by the env steps trained in this process
                else elapsed / (count - busy) * (len(todo) - count)
            )  # only baselines so far: by runs
            print(
                f"[{done + count}/{len(runs)}] {run.label}: final return "
                f"{output['curve'][-1]['mean']:.2f} ({output['wall_time']:.0f} s) -> {path}; "
                f"elapsed {_duration(elapsed)}, ETA {_duration(eta)}",
                flush=True,
            )
    if busy:
        print(
            f"{busy} runs left to the other processes that are training them; re-run the command after they "
            "end to include them",
            flush=True,
        )
    if (failed or busy) and not tables.read_folders([args.out])[0]:  # nothing finished yet: no report to write
        print(f"no finished result in {args.out} yet: no report", flush=True)
        return failed
    table = report.write_report(args.out)
    print(table)
    return failed


def _duration(seconds: float) -> str:
    minutes, seconds = divmod(int(seconds), 60)
    hours, minutes = divmod(minutes, 60)
    return f"{hours}h{minutes:02d}m" if hours else f"{minutes}m{seconds:02d}s"


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.compare", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--preset", choices=sorted(PRESETS), default="quick", help="the grid of runs (default quick)")
    parser.add_argument("--envs", nargs="+", help="env ids (default: the preset's)")
    parser.add_argument("--algos", nargs="+", help="algorithms (default: the preset's for each env)")
    parser.add_argument("--seeds", type=int, help="seeds 0..N-1 (default: the preset's)")
    parser.add_argument(
        "--first-seed",
        type=int,
        default=0,
        metavar="K",
        help="the first seed: --seeds N runs seeds K..K+N-1 (default 0); e.g. to grow one seed of a "
        "campaign to a larger budget, or to share a campaign's seeds among machines",
    )
    parser.add_argument("--timesteps", type=int, help="env steps per run (default: the preset's)")
    parser.add_argument("--eval-freq", type=int, help="env steps between evaluations (default: the preset's)")
    parser.add_argument("--eval-episodes", type=int, help="episodes per evaluation (default: the preset's)")
    parser.add_argument(
        "--update-to-data",
        type=float,
        metavar="RATIO",
        help="gradient steps per env step of every SAC variant (default: the YAML entry's, 1 for "
        "the reference settings); e.g. 0.25 when compute-bound",
    )
    parser.add_argument(
        "--env-kwargs",
        type=env_kwarg,
        nargs="+",
        default=[],
        metavar="KEY=VALUE",
        help="keyword arguments of every env, training and evaluation (VALUE a Python literal, "
        "e.g. max_tap_change=2); put such a variant in its own --out folder",
    )
    parser.add_argument(
        "--eval-days",
        choices=EVAL_DAYS,
        default="test",
        help="PowerGym: the days runs are evaluated on (default test, the final numbers); "
        "validation trains on the fit days and evaluates on the validation days, the splits "
        "of benchmarks.tune, to choose between entries without the test days",
    )
    add_params_argument(
        parser,
        "overrides of every learner's YAML entry (VALUE a Python literal, e.g. "
        "ent_coef=\"'auto_0.01'\"); put such a variant in its own --out folder",
    )
    parser.add_argument(
        "--entry",
        type=Path,
        metavar="FILE",
        help="the learner's YAML entries from FILE ({env id: entry}, as benchmarks.tune writes one "
        "per trial) instead of hyperparams/<algo>.yml; one learning algorithm; put such runs "
        "in their own --out folder",
    )
    parser.add_argument("--out", type=Path, help="results folder (default logs/benchmarks/<preset>)")
    parser.add_argument(
        "--checkpoint-every",
        type=int,
        default=checkpoint.DEFAULT_EVERY,
        metavar="N",
        help="save each run's state every N env steps, and at its end, so that re-running the "
        f"command continues it (default {checkpoint.DEFAULT_EVERY}; 0: no checkpoints)",
    )
    parser.add_argument(
        "--checkpoint-dir",
        type=Path,
        default=checkpoint.default_checkpoint_dir(),
        help=f"where checkpoints go (default: the user cache, {checkpoint.default_checkpoint_dir()})",
    )
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1, help="local processes (default: cores)")
    parser.add_argument("--ray-address", help="run on Ray: a cluster address, 'auto', or 'local'")
    args = parser.parse_args(argv)
    for option in ("env_kwargs", "params"):
        keys = [key for key, _ in getattr(args, option)]
        if len(set(keys)) < len(keys):
            parser.error(
                f"argument --{option.replace('_', '-')}: a key given twice in "
                f"{' '.join(sys.argv[1:] if argv is None else argv)}"
            )
        setattr(args, option, dict(getattr(args, option)))
    if "load_profiles" in args.env_kwargs:  # it would set the training and the evaluation days alike
        parser.error(
            "argument --env-kwargs: load_profiles is set by --eval-days (training and evaluation days "
            "differ); --env-kwargs would give both envs the same days"
        )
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
        print(
            f"{failed} runs failed or were stopped; re-run the same command to redo them (a stopped run "
            "continues from its checkpoint)",
            file=sys.stderr,
        )
        sys.exit(1)


if __name__ == "__main__":
    main()

"""
Tune integer SAC and its baselines with the same budget: the launcher's ``-optimize`` (rl_zoo3's Optuna loop),
one study per env and algorithm, the same number of trials and env steps per trial for each algorithm.

PowerGym trials train on the ``fit`` days and are scored on the ``validation`` days (both from the training
split, see docs/powergym.md); the test days are never seen. Each study is kept in an Optuna journal file
(``<storage-dir>/<study>.log``), so re-running the same command continues every unfinished study where it
stopped: a trial that was running when the command was killed is marked failed and replaced, so each study ends
with ``--trials`` finished (complete or pruned) trials. After each study its trials are written to
``<out>/<study>.csv``, its best trial as a YAML entry of the launcher to ``<out>/<study>.yml`` (what goes into
``sb3_intsac/hyperparams/<algo>.yml``, with a comment naming the study) and the summary of every study to
``<out>/summary.md``.

``--top K`` also writes the entries of the next best complete trials, to ``<out>/<study>-trial<N>.yml`` (N the
trial's number): a trial scored after a few env steps is chosen for what it learns early, so a study's few best
can be scored again at a run's full budget, on the validation days, before one is chosen (``python -m
benchmarks.compare --eval-days validation --entry <out>/<study>-trial<N>.yml``). With ``--report-only`` this
writes them from the studies' journals without running a trial. Either way the study's recorded command names
``python``, not the interpreter's path on the machine that ran it (:func:`path_free_command`).

``--discount-range LOW HIGH`` searches the discount over ``[LOW, HIGH]`` in every study (the launcher's option of
the same name) instead of rl_zoo3's 0.97..0.9999, which is made for long episodes: with 24-step PowerGym days a
discount near 1 makes the critic's target mostly the value of later days, which no action changes
(docs/benchmarks/powergym-notes.md, "Why integer SAC loses on 123Bus"). Give such a study its own ``--storage-dir``.

``--params KEY=VALUE ...`` fixes keys in every trial of every study (the launcher's ``-params``, as
``benchmarks.compare --params``), for every algorithm alike, and the written entries carry them: ``--params
env_wrapper=sb3_intsac.wrappers.FiniteHorizon`` tunes PowerGym as a finite-horizon problem (the hour in the
observation, the day's end a terminal state). An entry is written only with the ``--params`` its study ran with.

``--workers N`` runs N optimizing processes on one study at once (Optuna's own distributed mode over the
journal; rl_zoo3 counts running trials, so the study still ends with ``--trials`` trials). Worker ``i`` seeds
its sampler with ``--seed + i``, so the workers' first random trials differ; the trials themselves are never
seeded (rl_zoo3), and which trial TPE suggests next depends on which of the others have finished, so a
several-worker study is not repeatable trial for trial (its budget is the same).

    python -m benchmarks.tune --envs PowerGym-13Bus-v0 PowerGym-123Bus-v0 --algos ppo intsac \\
        --trials 20 --timesteps 10000 --out docs/benchmarks/tuning
"""

import argparse
import os
import subprocess
import sys
from pathlib import Path
from typing import Any

import optuna
import pandas as pd
import yaml
from optuna.trial import TrialState
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER

from benchmarks.runner.algos import env_settings, is_powergym
from benchmarks.runner.lifetime import preexec_exit_with_parent
from benchmarks.runner.results import atomic_path, write_text_atomic
from benchmarks.runner.spec import add_params_argument
from sb3_intsac.family import HYPERPARAMS_DIR
from sb3_intsac.zoo import HyperparameterError, add_discount_range_argument, register_algorithm, select_entry

DEFAULT_STORAGE_DIR = Path("logs") / "tuning"


def study_name(env_id: str, algo: str) -> str:
    """The study of ``algo`` on ``env_id``: ``<algo>-<env id>``."""
    return f"{algo}-{env_id}"


def env_kwargs_arguments(env_id: str) -> list[str]:
    """
    The launcher's env arguments of a trial: those of a ``benchmarks.compare --eval-days validation`` run
    (:func:`benchmarks.runner.algos.env_settings`), so PowerGym trains on the fit days and is scored on validation days.
    """
    if not is_powergym(env_id):
        return []

    def launcher(kwargs: dict[str, Any]) -> list[str]:  # load_profiles first, as the committed journals have it
        return [f"{key}:{value!r}" for key, value in sorted(kwargs.items(), key=lambda item: item[0] != "load_profiles")]

    env_kwargs, eval_env_kwargs = env_settings(env_id, "validation")
    return ["--env-kwargs", *launcher(env_kwargs), "--eval-env-kwargs", *launcher(eval_env_kwargs)]


def optimize_command(args: argparse.Namespace, env_id: str, algo: str, worker: int = 0) -> list[str]:
    """The ``python -m sb3_intsac.train -optimize`` command line of one study's ``worker``-th process."""
    storage = args.storage_dir / f"{study_name(env_id, algo)}.log"
    return [
        sys.executable,
        "-m",
        "sb3_intsac.train",
        "--algo",
        algo,
        "--env",
        env_id,
        "-n",
        str(args.timesteps),
        "-optimize",
        "--max-total-trials",
        str(args.trials),
        "--n-evaluations",
        str(args.evaluations),
        "--eval-episodes",
        str(args.eval_episodes),
        "--sampler",
        "tpe",
        "--pruner",
        "median",
        "--n-startup-trials",
        str(args.startup_trials),
        "--storage",
        str(storage),
        "--study-name",
        study_name(env_id, algo),
        "--seed",
        str(args.seed + worker),
        "--num-threads",
        "1",
        "--no-optim-plots",
        "-f",
        str(args.storage_dir / "runs"),
        *env_kwargs_arguments(env_id),
        *(["--discount-range", *map(str, args.discount_range)] if args.discount_range else []),
        *(["-params", *launcher_params(args.params)] if args.params else []),  # last: rl_zoo3's takes every item
    ]


def launcher_params(params: list[tuple[str, Any]]) -> list[str]:
    """The tuner's ``--params`` as the launcher's ``-params`` items (rl_zoo3's ``KEY:VALUE``, VALUE Python)."""
    return [f"{key}:{value!r}" for key, value in params]


def check_study_params(study: Any, name: str, params: list[tuple[str, Any]]) -> None:
    """
    :raise ValueError: unless the study's trials ran with these ``--params`` (rl_zoo3 records each study's
        command): an entry written with other ones would not be the entry the trials scored
    """
    command = str(study.user_attrs.get("command", ""))
    expected = " -params " + " ".join(launcher_params(params))
    if (expected not in command) if params else (" -params " in command):
        given = " ".join(f"{key}={value!r}" for key, value in params) or "none"
        raise ValueError(f"study {name} was not run with these --params ({given}); its command: {command}")


def _open_study(storage_path: Path, name: str):
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(storage_path)))
    return optuna.load_study(study_name=name, storage=storage), storage


def fail_stale_trials(storage_path: Path, name: str) -> int:
    """
    Mark the trials left ``RUNNING`` by a killed command as failed, so that they are replaced.

    Only one command works on a study at a time (its workers start after this), so every running trial found
    before it starts is stale.

    :return: how many were marked
    """
    if not storage_path.exists():
        return 0
    try:
        study, storage = _open_study(storage_path, name)
    except KeyError:  # the file exists but the study was never created
        return 0
    stale = study.get_trials(deepcopy=False, states=(TrialState.RUNNING,))
    for trial in stale:
        storage.set_trial_state_values(trial._trial_id, TrialState.FAIL)
    return len(stale)


def path_free_command(storage_path: Path, name: str) -> bool:
    """
    Record the study's command (rl_zoo3's ``command`` user attribute) with ``python`` for its interpreter.

    rl_zoo3 writes ``sys.orig_argv`` there, whose first item is the interpreter's path on the machine that ran the
    trials (:func:`optimize_command` starts them with ``sys.executable``); a committed journal names the project
    alone, so that path is replaced by ``python``, as the trials are started by hand.

    :return: whether the attribute was changed
    """
    study, _ = _open_study(storage_path, name)
    command = str(study.user_attrs.get("command", ""))
    interpreter, found, rest = command.partition(" -m ")  # the interpreter is all before "-m" (its path may hold spaces)
    if not found or ("/" not in interpreter and "\\" not in interpreter):  # already a bare name, or none recorded
        return False
    study.set_user_attr("command", f"python -m {rest}")
    return True


def trials_table(storage_path: Path, name: str) -> list[dict[str, Any]]:
    """Every finished trial of a study: number, state, value (the last evaluation's mean return), params, minutes."""
    study, _ = _open_study(storage_path, name)
    rows = []
    for trial in study.get_trials(states=(TrialState.COMPLETE, TrialState.PRUNED)):
        value = (
            trial.value
            if trial.value is not None
            else (trial.intermediate_values[max(trial.intermediate_values)] if trial.intermediate_values else None)
        )
        minutes = (trial.datetime_complete - trial.datetime_start).total_seconds() / 60
        rows.append(
            dict(
                number=trial.number,
                state=trial.state.name,
                value=value,
                minutes=round(minutes, 2),
                **trial.params,
                **{f"attr_{k}": v for k, v in trial.user_attrs.items()},
            )
        )
    return rows


def python_source(value: Any) -> str:
    """
    ``value`` as the Python that rl_zoo3 evaluates in a YAML ``policy_kwargs`` string (``nn`` in scope).

    :raises TypeError: for a value that has no such source (a class outside ``torch.nn``, an object)
    """
    if isinstance(value, dict):
        return "dict(" + ", ".join(f"{key}={python_source(item)}" for key, item in value.items()) + ")"
    if isinstance(value, list):
        return "[" + ", ".join(python_source(item) for item in value) + "]"
    if isinstance(value, type) and value.__module__.startswith("torch.nn"):
        return f"nn.{value.__name__}"
    if value is None or isinstance(value, (bool, int, float, str)):
        return repr(value)
    raise TypeError(f"cannot write {value!r} into a YAML policy_kwargs string")


def ranked_trials(study: Any) -> list[Any]:
    """A study's complete trials, the best (highest validation return) first; among equals the earlier first."""
    complete = [trial for trial in study.trials if trial.state.name == "COMPLETE"]
    return sorted(complete, key=lambda trial: (-trial.value, trial.number))


def _complete_trial(study: Any, storage_path: Path, name: str, number: int | None) -> Any:
    """The complete trial ``number`` of a study (its best where None)."""
    ranked = ranked_trials(study)
    if not ranked:
        raise ValueError(f"study {name} in {storage_path} has no complete trial")
    if number is None:
        return ranked[0]
    found = [trial for trial in ranked if trial.number == number]
    if not found:
        raise ValueError(
            f"study {name} in {storage_path} has no complete trial {number} (complete: "
            f"{', '.join(str(trial.number) for trial in sorted(ranked, key=lambda t: t.number))})"
        )
    return found[0]


def launcher_budget(env_id: str, algo: str) -> float:
    """
    ``n_timesteps`` of the launcher's YAML entry for an env (``sb3_intsac/hyperparams/<algo>.yml``, the entry a
    study starts from): the budget a tuned entry is run at. rl_zoo3 does not record it in the study.

    :raises ValueError: the file has no entry for the env, or the entry no ``n_timesteps``
    """
    path = HYPERPARAMS_DIR / f"{algo}.yml"
    try:
        _, entry = select_entry(yaml.safe_load(path.read_text()), env_id, is_atari=False)
        return float(entry["n_timesteps"])
    except (HyperparameterError, KeyError) as error:
        raise ValueError(f"{path}: no n_timesteps for {env_id} ({error})") from error


def tuned_entry(
    storage_path: Path,
    name: str,
    env_id: str,
    algo: str,
    params: list[tuple[str, Any]] | None = None,
    trial: int | None = None,
) -> dict[str, Any]:
    """
    A complete trial of a study (its best by default) as a YAML entry of the launcher: the study's ``policy``
    and ``n_timesteps`` (where the study has none, :func:`launcher_budget`), the tuner's ``--params`` (fixed in
    every trial), the algorithm's converter (rl_zoo3's ``HYPERPARAMS_CONVERTER``, the one ``--trial-id`` uses)
    applied to the trial's parameters, ``policy_kwargs`` as the string rl_zoo3 evaluates, and ``normalize``
    where the trial normalized.

    :param params: the tuner's ``--params`` (checked against the study's command, :func:`check_study_params`)
    :param trial: the trial's number, or None for the best
    :raises ValueError: when the study has no such complete trial, or ran with other ``--params``
    """
    register_algorithm()
    study, _ = _open_study(storage_path, name)
    chosen = _complete_trial(study, storage_path, name, trial)
    check_study_params(study, name, params or [])
    fixed, sampled = params, dict(chosen.params)
    normalize = sampled.pop("normalize", False)
    # rl_zoo3 keeps the study's own entry (the keys that were not tuned) as strings in the study's attributes
    untuned = {key: study.user_attrs[key] for key in ("n_timesteps", "policy") if key in study.user_attrs}
    if "policy" not in untuned:
        raise ValueError(f"study {name} in {storage_path} does not record its entry's policy (not made by rl_zoo3?)")
    budget = float(untuned.pop("n_timesteps")) if "n_timesteps" in untuned else launcher_budget(env_id, algo)
    entry = {"n_timesteps": budget, **untuned, **dict(fixed or []), **HYPERPARAMS_CONVERTER[algo](sampled)}
    if "policy_kwargs" in entry:
        entry["policy_kwargs"] = python_source(entry["policy_kwargs"])
    if normalize:
        entry["normalize"] = normalize
    return entry


def write_entry(
    out: Path,
    storage_path: Path,
    name: str,
    env_id: str,
    algo: str,
    params: list[tuple[str, Any]] | None = None,
    trial: int | None = None,
) -> Path:
    """
    Write ``{env_id: tuned_entry(...)}`` under a comment naming the study, the trial and its rank: the best
    trial to ``<out>/<name>.yml``, another one to ``<out>/<name>-trial<N>.yml``.

    :param trial: the trial's number, or None for the best
    """
    study, _ = _open_study(storage_path, name)
    chosen = _complete_trial(study, storage_path, name, trial)
    ranked = ranked_trials(study)
    rank = [t.number for t in ranked].index(chosen.number) + 1
    finished = sum(t.state.name in ("COMPLETE", "PRUNED") for t in study.trials)
    place = "the best" if rank == 1 else f"number {rank} by validation return"
    header = f"# {name}: trial {chosen.number}, validation return {chosen.value:.3f}, {place} of {finished} finished trials\n"
    path = out / (f"{name}.yml" if rank == 1 else f"{name}-trial{chosen.number}.yml")
    entry = tuned_entry(storage_path, name, env_id, algo, params, chosen.number)
    write_text_atomic(path, header + yaml.safe_dump({env_id: entry}, sort_keys=False))
    return path


def write_study(
    out: Path, storage_path: Path, name: str, env_id: str, algo: str, params: list[tuple[str, Any]] | None = None, top: int = 1
) -> dict[str, Any]:
    """
    Write ``<out>/<name>.csv`` and the entries of the ``top`` best complete trials (:func:`write_entry`);
    return the study's summary.
    """
    rows = trials_table(storage_path, name)
    out.mkdir(parents=True, exist_ok=True)
    with atomic_path(out / f"{name}.csv") as temporary:
        pd.DataFrame(rows).to_csv(temporary, index=False)
    study, _ = _open_study(storage_path, name)
    ranked = ranked_trials(study)
    for trial in ranked[:top]:
        write_entry(out, storage_path, name, env_id, algo, params, trial.number)
    complete = [row for row in rows if row["state"] == "COMPLETE"]
    best = next(row for row in complete if row["number"] == ranked[0].number) if ranked else None
    return dict(name=name, finished=len(rows), complete=len(complete), best=best, minutes=sum(row["minutes"] for row in rows))


def write_summary(out: Path, summaries: list[dict[str, Any]], command: list[str]) -> Path:
    """``<out>/summary.md``: per study the trials, the best validation return and its parameters."""
    lines = [
        "# Tuning studies",
        "",
        "```bash",
        " ".join(command),
        "```",
        "",
        "| study | finished trials (complete) | minutes | best trial | validation return | parameters |",
        "|---|---|---|---|---|---|",
    ]
    for summary in summaries:
        best = summary["best"]
        params = (
            ""
            if best is None
            else ", ".join(
                f"{key}={value}"
                for key, value in best.items()
                if key not in ("number", "state", "value", "minutes") and not key.startswith("attr_")
            )
        )
        lines.append(
            f"| {summary['name']} | {summary['finished']} ({summary['complete']}) | "
            f"{summary['minutes']:.0f} | {'-' if best is None else best['number']} | "
            f"{'-' if best is None else format(best['value'], '.3f')} | {params} |"
        )
    path = out / "summary.md"
    write_text_atomic(path, "\n".join(lines) + "\n")
    return path


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    """The command line (see the module docstring)."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.tune", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--envs", nargs="+", required=True, help="env ids")
    parser.add_argument("--algos", nargs="+", default=["ppo", "intsac"], help="algorithms (default ppo intsac)")
    parser.add_argument("--trials", type=int, default=20, help="finished trials per study (default 20)")
    parser.add_argument("--timesteps", type=int, default=10_000, help="env steps per trial (default 1e4)")
    parser.add_argument("--evaluations", type=int, default=2, help="evaluations per trial, for pruning (default 2)")
    parser.add_argument("--eval-episodes", type=int, default=18, help="episodes per evaluation (default 18)")
    parser.add_argument("--startup-trials", type=int, default=5, help="trials before TPE and pruning (default 5)")
    parser.add_argument("--seed", type=int, default=0, help="seed of the Optuna sampler (default 0)")
    parser.add_argument("--workers", type=int, default=1, help="optimizing processes per study, one core each (default 1)")
    add_discount_range_argument(
        parser,
        "search the discount over [LOW, HIGH] for every algorithm (the launcher's --discount-range; default: the "
        "samplers' 0.97..0.9999)",
    )
    add_params_argument(
        parser,
        "keys fixed in every trial of every study, as benchmarks.compare's --params (the "
        "launcher's -params), e.g. env_wrapper=sb3_intsac.wrappers.FiniteHorizon",
    )
    parser.add_argument(
        "--storage-dir",
        type=Path,
        default=DEFAULT_STORAGE_DIR,
        help=f"the studies' journal files and trial runs (default {DEFAULT_STORAGE_DIR})",
    )
    parser.add_argument("--out", type=Path, required=True, help="folder of the CSV tables and summary.md")
    parser.add_argument(
        "--top",
        type=int,
        default=1,
        metavar="K",
        help="write the entries of the K best complete trials of each study (default 1: the best)",
    )
    parser.add_argument(
        "--report-only",
        action="store_true",
        help="write the tables of the studies as they are (finished or not), run no trial",
    )
    args = parser.parse_args(argv)
    for name in ("trials", "timesteps", "evaluations", "eval_episodes", "workers", "top"):
        if getattr(args, name) < 1:
            parser.error(f"--{name.replace('_', '-')} must be at least 1")
    if args.out.exists() and not args.out.is_dir():
        parser.error(f"--out {args.out} is not a folder")
    return args


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.tune``."""
    args = parse_args(argv)
    command = ["python", "-m", "benchmarks.tune", *(sys.argv[1:] if argv is None else argv)]
    args.storage_dir.mkdir(parents=True, exist_ok=True)
    if args.report_only:
        command = [*command[:3], *(a for a in command[3:] if a != "--report-only")]  # the command that runs them
    summaries = []
    for env_id in args.envs:
        for algo in args.algos:
            name = study_name(env_id, algo)
            storage_path = args.storage_dir / f"{name}.log"
            if args.report_only:
                if not storage_path.exists():
                    continue
            else:
                stale = fail_stale_trials(storage_path, name)
                if stale:
                    print(f"{name}: {stale} trial(s) interrupted earlier, marked failed and redone", flush=True)
                print(f"{name}: up to {args.trials} trials of {args.timesteps} steps, {args.workers} worker(s)", flush=True)
                # the study's processes end with this one (a killed tuner leaves no trial training on)
                workers = [
                    subprocess.Popen(
                        optimize_command(args, env_id, algo, worker),
                        env={**os.environ, "OMP_NUM_THREADS": "1"},
                        preexec_fn=preexec_exit_with_parent,
                    )
                    for worker in range(args.workers)
                ]
                codes = [worker.wait() for worker in workers]
                if any(codes):
                    print(f"error: study {name} failed (exit codes {codes}); re-run to continue it", file=sys.stderr)
                    sys.exit(1)
            path_free_command(storage_path, name)
            summaries.append(write_study(args.out, storage_path, name, env_id, algo, args.params, args.top))
            write_summary(args.out, summaries, command)
            best = summaries[-1]["best"]
            print(
                f"{name}: {summaries[-1]['finished']} trials, best validation return "
                f"{'-' if best is None else round(best['value'], 3)} -> {args.out}",
                flush=True,
            )


if __name__ == "__main__":
    main()

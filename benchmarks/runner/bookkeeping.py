"""
A sweep's bookkeeping: which runs of a results folder are left to do, writing a finished run's result file, and
the checks that keep two runners on one folder from spoiling each other's results.
"""

import datetime
import json
import subprocess
import tempfile
from pathlib import Path
from typing import Any

from benchmarks.runner.algos import BASELINES, Run
from benchmarks.runner.results import FORMAT, InvalidResult, read_result, result_path, write_atomic
from benchmarks.runner.spec import changed_entry, differences, entry_hyperparams, extension, spec_key


def plan(runs: list[Run], results_dir: Path) -> tuple[list[Run], int]:
    """
    Which runs are left to do.

    A finished run with a smaller budget and otherwise the same specification is to do as well: it is extended
    (continued from its last checkpoint, where there is one).

    :param runs: every run of the sweep
    :param results_dir: the sweep's folder
    :return: the runs to do and the number already finished
    :raise ValueError: a finished result was made with another specification (another budget, say), or with other
        hyperparameters than the run's YAML entry gives now (:func:`~benchmarks.runner.spec.entry_hyperparams`)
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
                mismatched.append(f"  {path}: made with another YAML entry (commit {result.get('git_commit')}): {changed}")
                continue
        if old == new:
            done += 1
        elif (
            {**old, "timesteps": None} == {**new, "timesteps": None}
            and old["timesteps"] < new["timesteps"]
            and run.algo not in BASELINES
        ):
            found = extension([old["timesteps"], new["timesteps"]], result.get("hyperparams") or {})
            caveat = f" ({found['note']})" if found and found["schedules"] else ""
            print(f"extending {path} from {old['timesteps']} to {new['timesteps']} steps{caveat}", flush=True)
            todo.append(run)
        else:
            mismatched.append(f"  {path}: {differences(spec_key(result['run']), spec_key(run), 'asked')}")
    if mismatched:
        raise ValueError(
            "finished runs were made with other settings; use another --out, or delete them to redo "
            "them:\n" + "\n".join(mismatched)
        )
    return todo, done


def finish(run: Run, output: dict[str, Any], results_dir: Path, command: list[str]) -> Path:
    """
    Write one finished run's result file (atomically).

    :param run: the run's specification
    :param output: what :func:`benchmarks.runner.train.run_one` returned
    :param results_dir: the sweep's folder
    :param command: the command line of the sweep
    :return: the file's path
    """
    path = result_path(results_dir, run.env, run.algo, run.seed)
    write_atomic(
        path,
        dict(
            format=FORMAT,
            status="done",
            preset=run.preset,
            run=run.as_dict(),
            **output,
            command=command,
            git_commit=_git_commit(),
            finished=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
        ),
    )
    return path


def _git_commit() -> str | None:
    try:
        return subprocess.run(
            ["git", "rev-parse", "HEAD"], capture_output=True, text=True, check=True, cwd=Path(__file__).parent
        ).stdout.strip()
    except (OSError, subprocess.CalledProcessError):
        return None


def modified_ns(path: Path) -> int | None:
    """A file's modification time (ns), None where there is none: whether it was written since."""
    try:
        return path.stat().st_mtime_ns
    except FileNotFoundError:
        return None


def finished_meanwhile(run: Run, results_dir: Path, stamp: int | None) -> bool:
    """
    Whether another process wrote this run's finished result since the sweep planned it (``stamp``, its file's
    :func:`modified_ns` then): two runners on one folder, the other one first. Its file is then kept, not replaced.
    """
    path = result_path(results_dir, run.env, run.algo, run.seed)
    if modified_ns(path) == stamp:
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
    :param output: its result (:func:`benchmarks.runner.train.run_one`), or None for a run still to do (counted as
        trained from step 0, though it may resume from a checkpoint)
    :return: 0 for a baseline; else the run's budget less the step its last leg resumed at
    """
    if run.algo in BASELINES:
        return 0
    resumed_from = output["resumed_from"] if output else []
    return run.timesteps - (resumed_from[-1] if resumed_from else 0)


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

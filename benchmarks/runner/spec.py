"""
A run's identity: which part of its specification a finished result or a checkpoint must match, the YAML entry
it trains with now, what an extension to a larger budget is, and the command line's ``KEY=VALUE`` and ``--entry``
values that become part of a specification.
"""

import argparse
import ast
import contextlib
import io
import json
import tempfile
from pathlib import Path
from typing import Any

import yaml

from benchmarks.runner.algos import BASELINES, Run
from benchmarks.runner.zoo import experiment_manager, recorded_hyperparams
from sb3_intsac.zoo import schedules


def spec_key(run: Run | dict[str, Any]) -> dict[str, Any]:
    """
    The part of a run's specification that must match for a finished result to count: not the preset's name,
    nor where its checkpoints go.

    :param run: a run, or the ``run`` entry of a result file
    """
    entries = run.as_dict() if isinstance(run, Run) else run
    # no ``params`` / ``entry`` is the same as none given (result files written before them have no such key)
    return {
        key: value
        for key, value in entries.items()
        if key not in ("preset", "checkpoint") and not (key in ("params", "entry") and not value)
    }


def checkpoint_spec(run: Run) -> dict[str, Any]:
    """What a run's checkpoint must match: its specification without the budget (which may grow)."""
    return {key: value for key, value in spec_key(run).items() if key != "timesteps"}


def entry_hyperparams(run: Run) -> dict[str, Any]:
    """
    The hyperparameters a run gets now: its YAML entry (``hyperparams/*.yml``) with ``--params`` and the runner's
    changes, as its result file and its checkpoints record them (``hyperparams``); none for a baseline.

    A finished result or a checkpoint that records others was made with an entry edited since, so it is not this
    run's (:func:`benchmarks.runner.bookkeeping.plan` refuses the result, :mod:`benchmarks.runner.train` the checkpoint).

    :param run: the run's specification
    """
    if run.algo in BASELINES:
        return {}
    with (
        tempfile.TemporaryDirectory(prefix="sb3_intsac_benchmark_") as log_folder,
        contextlib.redirect_stdout(io.StringIO()),
    ):  # rl_zoo3 says where it reads the entry from
        manager = experiment_manager(run, log_folder)
        _, saved_hyperparams = manager.read_hyperparameters()
    return recorded_hyperparams(manager, saved_hyperparams)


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
    before, after = ({key: value for key, value in record.items() if key != "n_timesteps"} for record in (recorded, now))
    return differences(before, after, "now") or None


def differences(before: dict[str, Any], after: dict[str, Any], word: str) -> str:
    """The keys on which two records differ, as ``key <before> (<word> <after>)``."""
    keys = sorted(set(before) | set(after))
    return ", ".join(
        f"{key} {before.get(key)!r} ({word} {after.get(key)!r})" for key in keys if before.get(key) != after.get(key)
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

    steps = " then ".join(str(budget) for budget in budgets)
    found = schedules(hyperparams)
    if found:
        named = ", ".join(f"{key} {value}" for key, value in found.items())
        note = (
            f"extended, not one run of {budgets[-1]} steps: trained to {steps} steps, its schedules ({named}) "
            "running over each budget in turn and jumping back up at each extension"
        )
    else:
        note = f"extended: trained to {steps} steps; it has no schedule, so it is as one run of {budgets[-1]} steps"
    return dict(budgets=budgets, schedules=found, note=note)


def given_entry(path: Path, env_id: str) -> dict[str, Any]:
    """
    The YAML entry of ``env_id`` in an ``--entry`` file (``{env id: entry}``, the launcher's ``-conf`` format).

    :raise ValueError: a file that cannot be read, is no such mapping, or has no entry for the env
    """
    try:
        entries = yaml.safe_load(path.read_text())
    except (OSError, yaml.YAMLError) as error:
        raise ValueError(f"--entry {path}: cannot read it ({error})") from error
    if not isinstance(entries, dict) or not all(isinstance(entry, dict) for entry in entries.values()):
        raise ValueError(f"--entry {path}: not a YAML mapping of env ids to entries (what benchmarks.tune writes)")
    if env_id not in entries:
        raise ValueError(f"--entry {path} has no entry for {env_id} (it has {', '.join(map(str, entries)) or 'none'})")
    return json.loads(json.dumps(entries[env_id]))  # as a result file records it


def add_params_argument(parser: argparse.ArgumentParser, help: str) -> None:
    """``--params KEY=VALUE ...`` (:func:`env_kwarg` items): overrides of a YAML entry's keys (the launcher's ``-params``)."""
    parser.add_argument("--params", type=env_kwarg, nargs="+", default=[], metavar="KEY=VALUE", help=help)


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

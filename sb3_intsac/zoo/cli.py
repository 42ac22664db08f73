"""
The command line of ``python -m sb3_intsac.train`` and ``python -m sb3_intsac.enjoy``: rl_zoo3's ``train()`` and
``enjoy()`` with an argument parser that knows the launcher's extras (:func:`make_parser_class`) and checks the env,
the model file and the run up front, and :func:`run`.
"""

import argparse
import contextlib
import difflib
import importlib
import io
import os
import sys
import types
import zipfile
from typing import Any

import gymnasium as gym
from rl_zoo3.utils import ALGOS, get_model_path

from sb3_intsac.common import IntegerActionsMixin
from sb3_intsac.family import INTEGER_ALGORITHMS
from sb3_intsac.zoo.entries import HyperparameterError, check_discount_range
from sb3_intsac.zoo.manager import IntegerExperimentManager
from sb3_intsac.zoo.registry import DEFAULT_N_BINS, import_env_packages, patched, register_algorithm


def _check_env(parser: argparse.ArgumentParser, env_id: str, gym_packages: list[str]) -> None:
    for module in gym_packages:
        importlib.import_module(module)
    registered = sorted(gym.envs.registry.keys())
    if env_id not in registered:
        close = difflib.get_close_matches(env_id, registered, n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        parser.error(f"argument --env: unknown environment '{env_id}'{hint}\nRegistered environments: {', '.join(registered)}")


def _check_run_exists(parser: argparse.ArgumentParser, parsed: argparse.Namespace) -> None:
    """``enjoy`` needs a trained run: look it up as rl_zoo3's ``enjoy`` will, and say so plainly if there is none."""
    try:
        with contextlib.redirect_stdout(io.StringIO()):  # "Loading latest experiment, id=..." comes again later
            _, model_path, _ = get_model_path(
                parsed.exp_id,
                parsed.folder,
                parsed.algo,
                parsed.env,
                parsed.load_best,
                parsed.load_checkpoint,
                parsed.load_last_checkpoint,
            )
    except (AssertionError, ValueError) as error:
        if "rl-trained-agents" not in parsed.folder:  # rl_zoo3 downloads those from the hub
            parser.error(f"{error} (train one with python -m sb3_intsac.train, or give -f / --exp-id)")
        return
    _check_model_file(parser, str(model_path), "the model")


def _check_model_file(parser: argparse.ArgumentParser, path: str, what: str) -> None:
    """A model file must exist and be a zip archive (what SB3 saves): else one error line, exit 2."""
    if not os.path.isfile(path):
        parser.error(f"{what} {path} does not exist")
    if not path.endswith(".zip") or not zipfile.is_zipfile(path):
        parser.error(
            f"{what} {path} is not a model SB3 can load: not a zip archive (a truncated or corrupt file, or not a model)"
        )


def _parse_categorical(parser: argparse.ArgumentParser, values: list[str]) -> bool | list[int]:
    """``--categorical all`` / ``none`` / ``K ...`` as the constructor's ``categorical``."""
    if len(values) == 1 and values[0] in ("all", "none"):
        return values[0] == "all"
    try:
        return [int(value) for value in values]
    except ValueError:
        parser.error(f"argument --categorical: expected all, none or dimension indices, got {' '.join(values)}")


def add_discount_range_argument(parser: argparse.ArgumentParser, help_text: str) -> None:
    """``--discount-range LOW HIGH`` (:class:`~sb3_intsac.zoo.manager.DiscountRangeTrial`), as the launcher and
    ``benchmarks.tune`` take it; checked with :func:`~sb3_intsac.zoo.entries.check_discount_range`."""
    parser.add_argument("--discount-range", type=float, nargs=2, metavar=("LOW", "HIGH"), default=None, help=help_text)


def make_parser_class(command: str) -> type[argparse.ArgumentParser]:
    """
    An ``ArgumentParser`` for rl_zoo3's ``train()`` / ``enjoy()`` that knows the launcher's extras.

    :param command: ``"train"`` (adds ``--n-bins``) or ``"enjoy"`` (looks for runs in ``logs`` by default)
    :return: the parser class
    """

    class LauncherArgumentParser(argparse.ArgumentParser):
        def parse_args(self, args=None, namespace=None):
            if command == "train":
                # One torch thread unless asked otherwise: as fast alone as PyTorch's one per core for SAC's small
                # matrices, and several times faster beside any other process (docs/training.md, Threads)
                self.set_defaults(num_threads=1)
                self.add_argument(
                    "--n-bins",
                    type=int,
                    default=None,
                    help="Grid points per dimension of a Box action space for intsac, inttqc, intcrossq and ppo "
                    f"(default: the entry's n_bins, else {DEFAULT_N_BINS})",
                )
                self.add_argument(
                    "--categorical",
                    nargs="+",
                    metavar="all|none|K",
                    default=None,
                    help="For intsac, inttqc and intcrossq: the integer dimensions whose one-hot the critic sees "
                    "(unordered choices): all, none, or their indices (default: the entry's categorical, else the "
                    "action space's: categorical for Discrete, ordinal otherwise)",
                )
                add_discount_range_argument(
                    self,
                    "With -optimize: search the discount gamma over [LOW, HIGH] (log-uniform in 1 - gamma) "
                    "instead of the sampler's 0.97..0.9999, for every algorithm",
                )
            else:
                self.set_defaults(folder="logs")
            parsed = super().parse_args(args, namespace)
            if command == "train" and parsed.n_bins is not None and parsed.n_bins < 2:
                self.error("argument --n-bins: must be at least 2")
            # rl_zoo3 reads any -n below 1 as "the entry's budget" (its default is -1): a 0 or -5 given by hand
            # would silently train the entry's whole budget
            if command == "train" and parsed.n_timesteps != -1 and parsed.n_timesteps < 1:
                self.error(
                    f"argument -n/--n-timesteps: must be at least 1, not {parsed.n_timesteps} (leave it out "
                    "for the entry's n_timesteps)"
                )
            if command == "train" and parsed.categorical is not None:
                parsed.categorical = _parse_categorical(self, parsed.categorical)
            if command == "train" and parsed.discount_range is not None:
                if not parsed.optimize_hyperparameters:
                    self.error("argument --discount-range: only with -optimize (a run's discount is its gamma)")
                try:
                    check_discount_range(*parsed.discount_range)
                except HyperparameterError as error:
                    self.error(f"argument {error}")
            _check_env(self, str(parsed.env), parsed.gym_packages)
            if command == "train" and parsed.trained_agent:
                _check_model_file(self, parsed.trained_agent, "argument -i/--trained-agent:")
            if command == "enjoy":
                _check_run_exists(self, parsed)
            return parsed

    return LauncherArgumentParser


class EnjoyLoader:
    """What ``enjoy`` loads an integer algorithm with: its ``load`` without the memory of a replay buffer.

    rl_zoo3's ``enjoy`` loads its own off-policy algorithms with ``buffer_size=1`` (evaluating needs no replay
    buffer); its list of them is local to ``enjoy()``, so the integer algorithms get the same through this.

    :param algorithm: the integer algorithm class
    """

    def __init__(self, algorithm: type[IntegerActionsMixin]):
        self.algorithm = algorithm

    def load(self, path: Any, *args: Any, **kwargs: Any) -> Any:
        """The algorithm's ``load`` with ``buffer_size=1`` unless given; returns a model of that algorithm."""
        kwargs.setdefault("buffer_size", 1)
        return self.algorithm.load(path, *args, **kwargs)


def run(command: str) -> None:
    """
    Run rl_zoo3's ``train()`` or ``enjoy()`` with the integer algorithms registered and the launcher's defaults.

    :param command: ``"train"`` or ``"enjoy"``
    """
    register_algorithm()
    import_env_packages()
    module = importlib.import_module(f"rl_zoo3.{command}")
    argparse_module = types.SimpleNamespace(**vars(argparse))
    argparse_module.ArgumentParser = make_parser_class(command)
    patches: dict[str, Any] = {"argparse": argparse_module}
    if command == "train":
        patches["ExperimentManager"] = IntegerExperimentManager
    else:
        patches["ALGOS"] = {**ALGOS, **{name: EnjoyLoader(algorithm) for name, algorithm in INTEGER_ALGORITHMS.items()}}
    try:
        from sb3_intsac.envs.powergym import PowerGymDataError, PowerGymDownloadError

        data_errors: tuple[type[Exception], ...] = (PowerGymDataError, PowerGymDownloadError)
    except ImportError:  # no powergym extra: no PowerGym env either
        data_errors = ()
    with patched(module, patches):
        try:
            getattr(module, command)()
        except HyperparameterError as error:
            print(f"error: {error}", file=sys.stderr)
            sys.exit(2)
        except data_errors as error:  # the env's data: its own clear message, not a traceback before it
            print(f"error: {error}", file=sys.stderr)
            sys.exit(1)

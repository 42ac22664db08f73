"""
Checking a YAML entry (or a ``-params`` override) before rl_zoo3 uses it, so that a mistake names the file, the entry
and the key: :func:`check_entry`, :func:`select_entry`, :func:`evaluate_policy_kwargs` and the ranges of the values.
"""

import difflib
import importlib
import inspect
from typing import Any

from rl_zoo3 import exp_manager as zoo_exp_manager
from rl_zoo3.utils import ALGOS

# Keys that rl_zoo3's ExperimentManager consumes itself, plus ours (``n_bins``)
ZOO_KEYS = {
    "n_timesteps",
    "n_envs",
    "normalize",
    "env_wrapper",
    "vec_env_wrapper",
    "frame_stack",
    "callback",
    "env_kwargs",
    "monitor_kwargs",
    "noise_type",
    "noise_std",
    "n_bins",
}
# Constructor arguments that the launcher passes itself, from the command line
COMMAND_LINE_KEYS = {
    "env": "--env",
    "seed": "--seed",
    "verbose": "--verbose",
    "device": "--device",
    "tensorboard_log": "--tensorboard-log",
}
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf", "delta_std")


def schedules(hyperparams: dict[str, Any]) -> dict[str, str]:
    """The entry's schedules (``learning_rate: lin_7.3e-4`` ...): rl_zoo3 runs each over the run's whole budget."""
    return {key: value for key, value in hyperparams.items() if key in SCHEDULE_KEYS and isinstance(value, str)}


# Numeric hyperparameters of SB3's algorithms: (kind, lowest, highest, lowest included); kind "int" or "float"
NUMBER_KEYS: dict[str, tuple[str, float, float, bool]] = {
    "batch_size": ("int", 1, float("inf"), True),
    "buffer_size": ("int", 1, float("inf"), True),
    "learning_starts": ("int", 0, float("inf"), True),
    "n_steps": ("int", 1, float("inf"), True),
    "n_epochs": ("int", 1, float("inf"), True),
    "n_envs": ("int", 1, float("inf"), True),
    "gamma": ("float", 0, 1, False),
    "gae_lambda": ("float", 0, 1, True),
    "tau": ("float", 0, 1, False),
    "target_entropy_fraction": ("float", 0, 1, False),
    "max_grad_norm": ("float", 0, float("inf"), False),
    "vf_coef": ("float", 0, float("inf"), True),
}


class HyperparameterError(ValueError):
    """A YAML file (or a ``-params`` override) that the launcher cannot use."""


def _constructor_parameters(algo_class: type) -> set[str]:
    """Names accepted by ``algo_class``'s constructor, as ``inspect.signature`` gives them (an integer algorithm's
    signature lists its parent's parameters too, :meth:`~sb3_intsac.common.IntegerActionsMixin.__init_subclass__`)."""
    parameters = inspect.signature(algo_class).parameters.values()
    return {p.name for p in parameters if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}


def evaluate_policy_kwargs(value: Any) -> dict[str, Any]:
    """
    Evaluate ``policy_kwargs`` the way rl_zoo3 does (a string is Python, with ``nn`` and ``th`` in scope).

    :param value: the YAML value, a dict or a string such as ``"dict(net_arch=[64, 64])"``
    :return: the keyword arguments as a dict
    """
    if isinstance(value, str):
        value = eval(value, dict(vars(zoo_exp_manager)))
    if not isinstance(value, dict):
        raise TypeError(f"expected a dict, got {type(value).__name__}")
    return value


def wrapper_names(value: Any) -> list[Any]:
    """The class names listed in an ``env_wrapper`` / ``callback`` value (a name, a {name: kwargs}, or a list)."""
    entries = value if isinstance(value, list) else [value]
    return [next(iter(entry)) if isinstance(entry, dict) and len(entry) == 1 else entry for entry in entries]


def check_entry(hyperparams: dict[str, Any], algo: str) -> None:
    """
    Check one YAML entry before rl_zoo3 uses it.

    :param hyperparams: the entry (after ``-params`` overrides)
    :param algo: the algorithm name (a key of ``ALGOS``)
    :raise HyperparameterError: naming the key that is unknown, missing or has a value that cannot be used
    """
    accepted = ZOO_KEYS | _constructor_parameters(ALGOS[algo])
    for key, value in hyperparams.items():
        if key in COMMAND_LINE_KEYS:
            raise HyperparameterError(f"key '{key}': set it on the command line ({COMMAND_LINE_KEYS[key]})")
        if key not in accepted:
            close = difflib.get_close_matches(key, sorted(accepted), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise HyperparameterError(f"key '{key}': not a hyperparameter of {ALGOS[algo].__name__}{hint}")
        try:
            _check_value(key, value)
        except Exception as error:
            raise HyperparameterError(f"key '{key}': invalid value {value!r}: {error}") from error
    if "policy" not in hyperparams:
        raise HyperparameterError("key 'policy': missing (e.g. policy: 'MlpPolicy')")
    if "n_timesteps" not in hyperparams:
        raise HyperparameterError("key 'n_timesteps': missing (-n overrides it, but rl_zoo3 needs it)")


def _check_value(key: str, value: Any) -> None:
    if key == "policy_kwargs":
        evaluate_policy_kwargs(value)
    elif key in SCHEDULE_KEYS and isinstance(value, str):
        schedule, _, initial_value = value.partition("_")
        if schedule != "lin":
            raise ValueError("expected a number or a linear schedule lin_<initial value>")
        float(initial_value)
    elif key == "n_timesteps":
        int(value)
    elif key in NUMBER_KEYS:
        _check_number(value, *NUMBER_KEYS[key])
    elif key == "n_bins":
        if not isinstance(value, int) or value < 2:
            raise ValueError("expected an integer >= 2")
    elif key == "categorical":
        if not (
            value is None
            or isinstance(value, bool)
            or (isinstance(value, list) and all(isinstance(k, int) and not isinstance(k, bool) for k in value))
        ):
            raise ValueError("expected true (every integer dimension), false (none) or a list of dimension indices")
    elif key in ("env_wrapper", "vec_env_wrapper", "callback") and value is not None:
        for name in wrapper_names(value):
            if isinstance(name, str):
                module, _, attribute = name.rpartition(".")
                getattr(importlib.import_module(module), attribute)


def _check_number(value: Any, kind: str, low: float, high: float, low_included: bool) -> None:
    """A number of the right kind in ``[low, high]`` (``(low, high]`` unless ``low_included``)."""
    integral = isinstance(value, int) or (isinstance(value, float) and value.is_integer() and kind == "int")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (kind == "int" and not integral):
        raise ValueError(f"expected {'an integer' if kind == 'int' else 'a number'}")
    if not (low <= value <= high) or (value == low and not low_included):
        bracket = "[" if low_included else "("
        raise ValueError(f"expected a value in {bracket}{low:g}, {high:g}]")


def select_entry(hyperparams_dict: dict[str, Any], env_id: str, is_atari: bool) -> tuple[str, dict[str, Any]]:
    """The entry rl_zoo3 will pick: the env id, else ``atari`` for Atari games, else ``default``."""
    for name in (env_id, "atari" if is_atari else None, "default"):
        if name is not None and name in hyperparams_dict:
            return name, hyperparams_dict[name]
    raise HyperparameterError(f"no entry '{env_id}' and no 'default' entry")


def check_discount_range(low: float, high: float) -> None:
    """
    :raise HyperparameterError: unless ``0 < low < high < 1``
    """
    if not 0 < low < high < 1:
        raise HyperparameterError(f"--discount-range {low:g} {high:g}: expected 0 < LOW < HIGH < 1")

"""
The launcher's registrations in rl_zoo3: the integer algorithms (classes, Optuna samplers, converter), the project's
env packages, the wrappers the launcher adds itself, and a scoped swap of rl_zoo3's names (:func:`patched`).
"""

import contextlib
import importlib
from collections.abc import Callable, Iterator
from typing import Any

from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
from rl_zoo3.utils import ALGOS

from sb3_intsac.family import ALGORITHMS, INTEGER_ALGORITHMS
from sb3_intsac.samplers import convert_intsac_params

# Algorithms whose default YAML is shipped with this package (the others keep rl_zoo3's)
OWN_ALGOS = (*INTEGER_ALGORITHMS, "sac", "ppo")
DEFAULT_N_BINS = 17
DISCRETIZE_WRAPPER = "sb3_intsac.wrappers.Discretize"
MASK_WRAPPER = "sb3_intsac.masks.ActionMaskObservation"


def import_env_packages() -> None:
    """
    Register the project's environments in gymnasium's registry.

    PyBullet envs come from ``pybullet_envs_gymnasium`` (extra ``bullet``), the PowerGym envs from
    ``sb3_intsac.envs.powergym`` (extra ``powergym``); either is skipped when it is not installed.
    """
    for module in ("pybullet_envs_gymnasium", "sb3_intsac.envs.powergym"):
        try:
            importlib.import_module(module)
        except ImportError:
            pass


def register_algorithm() -> None:
    """Add the integer algorithms to rl_zoo3's algorithms, samplers and converters (idempotent)."""
    for name, spec in ALGORITHMS.items():
        ALGOS[name] = spec.algorithm
        HYPERPARAMS_SAMPLER[name] = spec.sampler
        HYPERPARAMS_CONVERTER[name] = convert_intsac_params


@contextlib.contextmanager
def patched(target: Any, values: dict[str, Any], item: bool = False) -> Iterator[None]:
    """Temporarily set attributes (or items, with ``item=True``) of ``target``."""
    get: Callable = target.__getitem__ if item else lambda name: getattr(target, name)
    put: Callable = target.__setitem__ if item else lambda name, value: setattr(target, name, value)
    old = {name: get(name) for name in values}
    for name, value in values.items():
        put(name, value)
    try:
        yield
    finally:
        for name, value in old.items():
            put(name, value)

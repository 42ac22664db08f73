"""
The RL Zoo glue behind ``python -m sb3_intsac.train`` and ``python -m sb3_intsac.enjoy``.

rl_zoo3 does the work (argument parsing, env creation, callbacks, saving, Optuna); this package only

* registers ``intsac``, ``inttqc`` and ``intcrossq`` (:class:`~sb3_intsac.IntegerSAC`,
  :class:`~sb3_intsac.IntegerTQC`, :class:`~sb3_intsac.IntegerCrossQ`) next to rl_zoo3's algorithms, with
  Optuna samplers and a converter, and imports the env registrations (PyBullet, PowerGym) when they are installed
  (:mod:`~sb3_intsac.zoo.registry`),
* checks the YAML entry up front, so that a mistake names the file, the entry and the key
  (:mod:`~sb3_intsac.zoo.entries`),
* points the integer algorithms, ``sac`` and ``ppo`` at the YAML files shipped in ``sb3_intsac/hyperparams``, and
  applies ``--n-bins`` (the grid of a Box action space, for the integer algorithms and the discretized ``ppo``
  baseline), ``--categorical``, masks and continued runs (:mod:`~sb3_intsac.zoo.manager`),
* checks ``--env``, a model file and a run before rl_zoo3 starts, and runs rl_zoo3's ``train()`` / ``enjoy()``
  (:mod:`~sb3_intsac.zoo.cli`).

Each module imports only those listed before it.
"""

from sb3_intsac.zoo.cli import EnjoyLoader, add_discount_range_argument, make_parser_class, run
from sb3_intsac.zoo.entries import (
    COMMAND_LINE_KEYS,
    NUMBER_KEYS,
    SCHEDULE_KEYS,
    ZOO_KEYS,
    HyperparameterError,
    check_discount_range,
    check_entry,
    evaluate_policy_kwargs,
    schedules,
    select_entry,
)
from sb3_intsac.zoo.manager import DiscountRangeTrial, IntegerExperimentManager, trained_n_bins
from sb3_intsac.zoo.registry import (
    DEFAULT_N_BINS,
    DISCRETIZE_WRAPPER,
    MASK_WRAPPER,
    OWN_ALGOS,
    import_env_packages,
    register_algorithm,
)

__all__ = [
    "COMMAND_LINE_KEYS",
    "DEFAULT_N_BINS",
    "DISCRETIZE_WRAPPER",
    "MASK_WRAPPER",
    "NUMBER_KEYS",
    "OWN_ALGOS",
    "SCHEDULE_KEYS",
    "ZOO_KEYS",
    "DiscountRangeTrial",
    "EnjoyLoader",
    "HyperparameterError",
    "add_discount_range_argument",
    "IntegerExperimentManager",
    "check_discount_range",
    "check_entry",
    "evaluate_policy_kwargs",
    "import_env_packages",
    "make_parser_class",
    "register_algorithm",
    "run",
    "schedules",
    "select_entry",
    "trained_n_bins",
]

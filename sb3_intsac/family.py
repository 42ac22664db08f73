"""
The integer algorithms of the SAC family, in one table (:data:`ALGORITHMS`) that the launcher, the benchmark runner,
its report, the throughput probe and the ONNX export read: by the name the launcher and the benchmarks use, the
algorithm, its continuous parent (class and rl_zoo3 name), its YAML file of entries, its Optuna sampler and the
names the tables and figures give both.
"""

from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from sb3_contrib import TQC, CrossQ
from stable_baselines3 import SAC
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm

from sb3_intsac.common import IntegerActionsMixin
from sb3_intsac.crossq import IntegerCrossQ
from sb3_intsac.intsac import IntegerSAC
from sb3_intsac.samplers import sample_intcrossq_params, sample_intsac_params, sample_inttqc_params
from sb3_intsac.tqc import IntegerTQC

#: The folder of the YAML entries shipped with the package (``<name>.yml``)
HYPERPARAMS_DIR = Path(__file__).parent / "hyperparams"


@dataclass(frozen=True)
class AlgorithmSpec:
    """
    One integer algorithm of the SAC family: its continuous parent with integer actions.

    :param name: the launcher's and rl_zoo3's name (``intsac``), also the benchmarks' (``intsac-d17``, ...)
    :param algorithm: the class (``IntegerSAC``)
    :param parent: rl_zoo3's name of the continuous parent (``sac``)
    :param parent_class: the continuous parent (SB3's ``SAC``)
    :param sampler: the Optuna sampler of the launcher's ``-optimize`` (rl_zoo3's signature)
    :param label: the name in tables and legends (``integer SAC``)
    :param parent_label: the continuous parent's (``SAC (continuous)``)
    """

    name: str
    algorithm: type[IntegerActionsMixin]
    parent: str
    parent_class: type[OffPolicyAlgorithm]
    sampler: Callable[..., dict[str, Any]]
    label: str
    parent_label: str

    @property
    def hyperparams_file(self) -> Path:
        """The YAML file of the algorithm's entries (``sb3_intsac/hyperparams/<name>.yml``)."""
        return HYPERPARAMS_DIR / f"{self.name}.yml"

    @property
    def policy_aliases(self) -> dict[str, type]:
        """The policy names the algorithm takes (``"MlpPolicy"``, ...), as SB3's ``policy_aliases``."""
        return dict(self.algorithm.policy_aliases)


#: Every integer algorithm, by name
ALGORITHMS: dict[str, AlgorithmSpec] = {
    spec.name: spec
    for spec in (
        AlgorithmSpec("intsac", IntegerSAC, "sac", SAC, sample_intsac_params, "integer SAC", "SAC (continuous)"),
        AlgorithmSpec("inttqc", IntegerTQC, "tqc", TQC, sample_inttqc_params, "integer TQC", "TQC (continuous)"),
        AlgorithmSpec(
            "intcrossq", IntegerCrossQ, "crossq", CrossQ, sample_intcrossq_params, "integer CrossQ", "CrossQ (continuous)"
        ),
    )
}
# Views of the table, by name
INTEGER_ALGORITHMS: dict[str, type[IntegerActionsMixin]] = {name: spec.algorithm for name, spec in ALGORITHMS.items()}
CONTINUOUS_PARENT: dict[str, str] = {name: spec.parent for name, spec in ALGORITHMS.items()}


def algorithm_for_policy(policy_class: object) -> type[IntegerActionsMixin] | None:
    """
    The integer algorithm that trains a policy class (a saved model's ``policy_class``), or None.

    :param policy_class: e.g. ``IntegerTQCPolicy`` or one of its subclasses
    """
    for algorithm in INTEGER_ALGORITHMS.values():
        if isinstance(policy_class, type) and issubclass(policy_class, algorithm.integer_policy):
            return algorithm
    return None

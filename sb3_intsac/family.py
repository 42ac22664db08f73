"""The integer algorithms of the SAC family, by the names the launcher and the benchmarks use."""

from sb3_intsac.common import IntegerActionsMixin
from sb3_intsac.crossq import IntegerCrossQ
from sb3_intsac.intsac import IntegerSAC
from sb3_intsac.tqc import IntegerTQC

# launcher / rl_zoo3 name -> algorithm; each is its continuous parent (sac, tqc, crossq) with integer actions
INTEGER_ALGORITHMS: dict[str, type[IntegerActionsMixin]] = {
    "intsac": IntegerSAC,
    "inttqc": IntegerTQC,
    "intcrossq": IntegerCrossQ,
}
# the continuous algorithm (rl_zoo3's name) that each integer one extends
CONTINUOUS_PARENT = {"intsac": "sac", "inttqc": "tqc", "intcrossq": "crossq"}


def algorithm_for_policy(policy_class: object) -> type[IntegerActionsMixin] | None:
    """
    The integer algorithm that trains a policy class (a saved model's ``policy_class``), or None.

    :param policy_class: e.g. ``IntegerTQCPolicy`` or one of its subclasses
    """
    for algorithm in INTEGER_ALGORITHMS.values():
        if isinstance(policy_class, type) and issubclass(policy_class, algorithm.integer_policy):
            return algorithm
    return None

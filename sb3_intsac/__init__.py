"""sb3-intsac: Soft Actor-Critic with integer actions for Stable-Baselines3."""

from sb3_intsac.crossq import IntegerCrossQ, IntegerCrossQPolicy, MixedCrossQPolicy
from sb3_intsac.distributions import IntegerDistribution
from sb3_intsac.intsac import IntegerSAC
from sb3_intsac.mixed import MixedCnnPolicy, MixedMultiInputPolicy, MixedSACPolicy
from sb3_intsac.policies import IntegerCnnPolicy, IntegerMultiInputPolicy, IntegerSACPolicy
from sb3_intsac.spaces import IntegerBox, MixedBox
from sb3_intsac.tqc import IntegerTQC, IntegerTQCCnnPolicy, IntegerTQCMultiInputPolicy, IntegerTQCPolicy, MixedTQCPolicy
from sb3_intsac.version import __version__
from sb3_intsac.wrappers import Discretize, FiniteHorizon, MixedToBox, MultiDiscreteToBox, VecMixedToBox, VecMultiDiscreteToBox

__all__ = [
    "Discretize",
    "FiniteHorizon",
    "IntegerBox",
    "IntegerCnnPolicy",
    "IntegerCrossQ",
    "IntegerCrossQPolicy",
    "IntegerDistribution",
    "IntegerMultiInputPolicy",
    "IntegerSAC",
    "IntegerSACPolicy",
    "IntegerTQC",
    "IntegerTQCCnnPolicy",
    "IntegerTQCMultiInputPolicy",
    "IntegerTQCPolicy",
    "MixedBox",
    "MixedCnnPolicy",
    "MixedCrossQPolicy",
    "MixedMultiInputPolicy",
    "MixedSACPolicy",
    "MixedTQCPolicy",
    "MixedToBox",
    "MultiDiscreteToBox",
    "VecMixedToBox",
    "VecMultiDiscreteToBox",
    "__version__",
]

"""sb3-intsac: Soft Actor-Critic with integer actions for Stable-Baselines3."""

from sb3_intsac.distributions import IntegerDistribution
from sb3_intsac.intsac import IntegerSAC
from sb3_intsac.mixed import MixedCnnPolicy, MixedMultiInputPolicy, MixedSACPolicy
from sb3_intsac.policies import IntegerCnnPolicy, IntegerMultiInputPolicy, IntegerSACPolicy
from sb3_intsac.spaces import IntegerBox, MixedBox
from sb3_intsac.version import __version__
from sb3_intsac.wrappers import Discretize, MixedToBox, MultiDiscreteToBox, VecMixedToBox, VecMultiDiscreteToBox

__all__ = [
    "Discretize",
    "IntegerBox",
    "IntegerCnnPolicy",
    "IntegerDistribution",
    "IntegerMultiInputPolicy",
    "IntegerSAC",
    "IntegerSACPolicy",
    "MixedBox",
    "MixedCnnPolicy",
    "MixedMultiInputPolicy",
    "MixedSACPolicy",
    "MixedToBox",
    "MultiDiscreteToBox",
    "VecMixedToBox",
    "VecMultiDiscreteToBox",
    "__version__",
]

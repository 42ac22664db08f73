"""IntegerSAC: SB3's SAC with integer actions (aliases, on-grid warm-up, entropy target, guards)."""

from typing import ClassVar

from stable_baselines3 import SAC
from stable_baselines3.common.policies import BasePolicy

from sb3_intsac.common import IntegerActionsMixin
from sb3_intsac.mixed import MixedCnnPolicy, MixedMultiInputPolicy, MixedSACPolicy
from sb3_intsac.policies import IntegerCnnPolicy, IntegerMultiInputPolicy, IntegerSACPolicy


class IntegerSAC(IntegerActionsMixin, SAC):
    """
    Soft Actor-Critic with integer actions (straight-through Gumbel-Softmax actor, SB3's critics unchanged).

    Everything is SB3's :class:`~stable_baselines3.SAC` except the integer extras of
    :class:`~sb3_intsac.common.IntegerActionsMixin`: the aliases mean the integer policies (the mixed ones on a
    ``Tuple``/``Dict`` env), integer envs are wrapped for you and :meth:`predict` answers in their own space,
    warm-up and replay buffer stay on the grid, ``target_entropy="auto"`` is the positive
    ``target_entropy_fraction * sum_k log(n_k)``, and action noise and gSDE are refused.

    :param policy: the policy model to use (``"MlpPolicy"``, ``"CnnPolicy"``, ``"MultiInputPolicy"`` or a subclass
        of :class:`~sb3_intsac.policies.IntegerSACPolicy`)
    :param env: the environment to learn from (if registered in Gym, can be str)
    :param target_entropy_fraction: target entropy of ``ent_coef="auto"`` as a fraction of the maximum entropy
    :param kwargs: every other parameter of :class:`~stable_baselines3.SAC` (``ent_coef`` a float keeps a fixed
        temperature, as in the reference experiments)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": IntegerSACPolicy,
        "CnnPolicy": IntegerCnnPolicy,
        "MultiInputPolicy": IntegerMultiInputPolicy,
    }
    mixed_policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MixedSACPolicy,
        "CnnPolicy": MixedCnnPolicy,
        "MultiInputPolicy": MixedMultiInputPolicy,
    }
    integer_policy = IntegerSACPolicy
    policy: IntegerSACPolicy

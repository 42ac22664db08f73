"""IntegerTQC: sb3-contrib's TQC (truncated quantile critics) with integer actions.

TQC is SAC with distributional critics: each of its critics predicts ``n_quantiles`` quantiles of the return,
and the target drops the largest ones to control overestimation. Its actor, entropy and updates are SAC's, so
the integer actor (:class:`~sb3_intsac.policies.IntegerActor`) and the integer extras
(:class:`~sb3_intsac.common.IntegerActionsMixin`) combine with it unchanged; the quantile critics see the same
K grid values per action as continuous TQC's see K continuous ones.
"""

from typing import Any, ClassVar

from sb3_contrib import TQC
from sb3_contrib.tqc.policies import TQCPolicy
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor, CombinedExtractor, NatureCNN

from sb3_intsac.common import IntegerActionsMixin
from sb3_intsac.mixed import MixedActor, MixedPolicyMixin
from sb3_intsac.policies import IntegerActor, IntegerPolicyMixin


class IntegerTQCPolicy(IntegerPolicyMixin, TQCPolicy):  # type: ignore[misc]  # make_actor returns the integer actor
    """
    TQC policy with an :class:`~sb3_intsac.policies.IntegerActor`; TQC's quantile critics, unchanged.

    Usable stock: ``TQC(IntegerTQCPolicy, MultiDiscreteToBox(env))`` (then :class:`IntegerTQC` adds the integer
    warm-up, entropy target and ``predict`` in the env's own space).

    :param observation_space: Observation space
    :param action_space: Action space (a Box with ``n_bins``/``nvec``, or an IntegerBox)
    :param lr_schedule: Learning rate schedule (could be constant)
    :param kwargs: the integer parameters of :class:`~sb3_intsac.policies.IntegerPolicyMixin` (``n_bins``,
        ``nvec``, ``gumbel_temperature``, ``gumbel_rao_samples``) and every other parameter of sb3-contrib's
        ``TQCPolicy`` (``net_arch``, ``n_quantiles``, ``n_critics``, ...)
    """

    actor: IntegerActor  # type: ignore[assignment]


class IntegerTQCCnnPolicy(IntegerTQCPolicy):
    """:class:`IntegerTQCPolicy` with SB3's ``NatureCNN`` features extractor, for image observations."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)


class IntegerTQCMultiInputPolicy(IntegerTQCPolicy):
    """:class:`IntegerTQCPolicy` with SB3's ``CombinedExtractor``, for ``Dict`` observations."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)


class MixedTQCPolicy(MixedPolicyMixin, IntegerTQCPolicy):  # type: ignore[misc]  # as IntegerTQCPolicy
    """TQC policy for a :class:`~sb3_intsac.spaces.MixedBox`: a :class:`~sb3_intsac.mixed.MixedActor` and TQC's
    quantile critics, whose action input is the flat ``K_int + K_cont`` vector."""

    actor: MixedActor


class IntegerTQC(IntegerActionsMixin, TQC):
    """
    TQC with integer actions: sb3-contrib's :class:`~sb3_contrib.TQC` and the integer extras of
    :class:`~sb3_intsac.common.IntegerActionsMixin` (as :class:`~sb3_intsac.IntegerSAC` has them).

    :param policy: ``"MlpPolicy"``, ``"CnnPolicy"``, ``"MultiInputPolicy"`` or a subclass of
        :class:`IntegerTQCPolicy` (the ``MlpPolicy`` of a mixed integer and continuous env is :class:`MixedTQCPolicy`)
    :param env: the environment to learn from (if registered in Gym, can be str)
    :param target_entropy_fraction: target entropy of ``ent_coef="auto"`` as a fraction of the maximum entropy
    :param kwargs: every other parameter of :class:`~sb3_contrib.TQC` (``top_quantiles_to_drop_per_net``, ...)
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": IntegerTQCPolicy,
        "CnnPolicy": IntegerTQCCnnPolicy,
        "MultiInputPolicy": IntegerTQCMultiInputPolicy,
    }
    mixed_policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {"MlpPolicy": MixedTQCPolicy}
    integer_policy = IntegerTQCPolicy
    policy: IntegerTQCPolicy

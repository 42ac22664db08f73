"""IntegerCrossQ: sb3-contrib's CrossQ (batch-renormalized critics, no target networks) with integer actions.

CrossQ is SAC without target networks: its critics (and its actor) have BatchRenorm layers, and the critic
evaluates the current and the next state-action pairs in one joint batch. Its entropy and actor loss are SAC's,
so the integer extras (:class:`~sb3_intsac.common.IntegerActionsMixin`) combine with it unchanged. The integer
actor gets CrossQ's BatchRenorm layers in its trunk, as CrossQ's Gaussian actor has them
(:class:`BatchRenormTrunk`), and CrossQ's ``set_bn_training_mode`` switches them.

Invalid-action masks ride in a ``Dict`` observation (:mod:`sb3_intsac.masks`), which CrossQ's ``train`` would
concatenate with ``th.cat`` (current and next states, for one batch-norm pass): its replay buffer here
(:class:`CrossQDictReplayBuffer`) hands out the observations as a :class:`CatDict`, which ``th.cat``
concatenates key by key, through PyTorch's ``__torch_function__`` protocol.
"""

from collections.abc import Callable, Sequence
from functools import partial
from typing import TYPE_CHECKING, Any, ClassVar

import torch as th
from sb3_contrib import CrossQ
from sb3_contrib.common.torch_layers import BatchRenorm1d
from sb3_contrib.crossq.policies import CrossQPolicy
from stable_baselines3.common.buffers import DictReplayBuffer
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import CombinedExtractor, create_mlp
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize
from torch import nn

from sb3_intsac.common import IntegerActionsMixin
from sb3_intsac.mixed import MixedActor, MixedPolicyMixin
from sb3_intsac.policies import IntegerActor, IntegerPolicyMixin

if TYPE_CHECKING:  # for the type checker, the mixin is the integer actor it is combined with
    _ParentActor = IntegerActor
else:
    _ParentActor = object


class BatchRenormTrunk(_ParentActor):
    """
    CrossQ's actor trunk for an integer actor: BatchRenorm before every linear layer and after the last
    activation (sb3-contrib's CrossQ ``Actor`` builds its Gaussian actor's trunk the same way).

    Combine it first: ``class IntegerCrossQActor(BatchRenormTrunk, IntegerActor)``.

    :param batch_norm: whether to use BatchRenorm layers (default True)
    :param batch_norm_momentum: the rate of convergence of the batch renormalization statistics
    :param batch_norm_eps: a small value added to the variance to prevent division by zero
    :param renorm_warmup_steps: steps before the running statistics are used for normalization
    :param kwargs: the parameters of the integer actor
    """

    def __init__(
        self,
        *args: Any,
        batch_norm: bool = True,
        batch_norm_momentum: float = 0.01,
        batch_norm_eps: float = 0.001,
        renorm_warmup_steps: int = 100_000,
        **kwargs: Any,
    ):
        # Set before the actor's __init__, which builds the trunk through _trunk().
        self.batch_norm_params: dict[str, Any] = dict(
            batch_norm=batch_norm,
            batch_norm_momentum=batch_norm_momentum,
            batch_norm_eps=batch_norm_eps,
            renorm_warmup_steps=renorm_warmup_steps,
        )
        super().__init__(*args, **kwargs)

    def _trunk(self, features_dim: int, net_arch: list[int], activation_fn: type[nn.Module]) -> list[nn.Module]:
        if not self.batch_norm_params["batch_norm"]:
            return create_mlp(features_dim, -1, net_arch, activation_fn)
        renorm = partial(
            BatchRenorm1d,
            momentum=self.batch_norm_params["batch_norm_momentum"],
            eps=self.batch_norm_params["batch_norm_eps"],
            warmup_steps=self.batch_norm_params["renorm_warmup_steps"],
        )
        layers = create_mlp(features_dim, -1, net_arch, activation_fn, pre_linear_modules=[renorm])  # type: ignore[list-item]
        return layers + [renorm(net_arch[-1])] if net_arch else layers

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(self.batch_norm_params)
        return data

    def set_bn_training_mode(self, mode: bool) -> None:
        """
        Set the training mode of the BatchRenorm layers (what CrossQ's ``train`` calls around each forward pass).

        :param mode: whether the layers update their running statistics
        """
        for module in self.modules():
            if isinstance(module, BatchRenorm1d):
                module.train(mode)


class IntegerCrossQActor(BatchRenormTrunk, IntegerActor):
    """:class:`~sb3_intsac.policies.IntegerActor` with CrossQ's BatchRenorm trunk (:class:`BatchRenormTrunk`)."""


class MixedCrossQActor(BatchRenormTrunk, MixedActor):
    """:class:`~sb3_intsac.mixed.MixedActor` with CrossQ's BatchRenorm trunk (:class:`BatchRenormTrunk`)."""


class IntegerCrossQPolicy(IntegerPolicyMixin, CrossQPolicy):  # type: ignore[misc]  # make_actor returns the integer actor
    """
    CrossQ policy with an :class:`IntegerCrossQActor`; CrossQ's batch-renormalized critics, unchanged.

    Usable stock: ``CrossQ(IntegerCrossQPolicy, MultiDiscreteToBox(env))`` (then :class:`IntegerCrossQ` adds the
    integer warm-up, entropy target and ``predict`` in the env's own space).

    :param observation_space: Observation space
    :param action_space: Action space (a Box with ``n_bins``/``nvec``, or an IntegerBox)
    :param lr_schedule: Learning rate schedule (could be constant)
    :param kwargs: the integer parameters of :class:`~sb3_intsac.policies.IntegerPolicyMixin` (``n_bins``,
        ``nvec``, ``gumbel_temperature``, ``gumbel_rao_samples``) and every other parameter of sb3-contrib's
        ``CrossQPolicy`` (``net_arch``, the ``batch_norm*`` and ``renorm_warmup_steps`` of actor and critics, ...)
    """

    actor: IntegerCrossQActor  # type: ignore[assignment]
    actor_class: type[IntegerActor] = IntegerCrossQActor


class MixedCrossQPolicy(MixedPolicyMixin, IntegerCrossQPolicy):  # type: ignore[misc]  # as IntegerCrossQPolicy
    """CrossQ policy for a :class:`~sb3_intsac.spaces.MixedBox`: a :class:`MixedCrossQActor` and CrossQ's
    critics, whose action input is the flat ``K_int + K_cont`` vector."""

    actor: MixedCrossQActor  # type: ignore[assignment]
    actor_class: type[IntegerActor] = MixedCrossQActor


class IntegerCrossQMultiInputPolicy(IntegerCrossQPolicy):
    """:class:`IntegerCrossQPolicy` with SB3's ``CombinedExtractor``, for ``Dict`` observations (masks among them)."""

    def __init__(self, *args: Any, **kwargs: Any):
        kwargs.setdefault("features_extractor_class", CombinedExtractor)
        super().__init__(*args, **kwargs)


class MixedCrossQMultiInputPolicy(MixedCrossQPolicy):
    """:class:`MixedCrossQPolicy` with SB3's ``CombinedExtractor``, for ``Dict`` observations (masks among them)."""

    def __init__(self, *args: Any, **kwargs: Any):
        kwargs.setdefault("features_extractor_class", CombinedExtractor)
        super().__init__(*args, **kwargs)


class CatDict(dict):
    """
    A ``Dict`` observation batch (key -> tensor of shape ``(batch, ...)``) that ``th.cat`` concatenates key by key:
    ``th.cat([a, b], dim=0)["k"] == th.cat([a["k"], b["k"]], dim=0)``, a :class:`CatDict` again. Other torch
    functions do not take it.
    """

    @classmethod
    def __torch_function__(
        cls, func: Callable, types: Sequence[type], args: tuple = (), kwargs: dict[str, Any] | None = None
    ) -> Any:
        if func is not th.cat:
            return NotImplemented
        kwargs = dict(kwargs or {})
        parts, rest = args[0], args[1:]
        if not all(isinstance(part, dict) for part in parts) or len({frozenset(part) for part in parts}) != 1:
            raise TypeError("th.cat of a CatDict takes only dicts with the same keys")
        return cls({key: th.cat([part[key] for part in parts], *rest, **kwargs) for key in parts[0]})


class CrossQDictReplayBuffer(DictReplayBuffer):
    """
    SB3's ``DictReplayBuffer`` whose samples' observations and next observations are each a :class:`CatDict`, so
    that CrossQ's joint forward pass of both takes them (what :class:`IntegerCrossQ` uses for ``Dict`` observations).
    """

    def sample(self, batch_size: int, env: VecNormalize | None = None) -> DictReplayBufferSamples:  # type: ignore[override]
        """SB3's sample, its observations as :class:`CatDict`."""
        samples = super().sample(batch_size, env)
        return samples._replace(
            observations=CatDict(samples.observations), next_observations=CatDict(samples.next_observations)
        )


class IntegerCrossQ(IntegerActionsMixin, CrossQ):
    """
    CrossQ with integer actions: sb3-contrib's :class:`~sb3_contrib.CrossQ` and the integer extras of
    :class:`~sb3_intsac.common.IntegerActionsMixin` (as :class:`~sb3_intsac.IntegerSAC` has them).

    :param policy: ``"MlpPolicy"``, ``"MultiInputPolicy"`` (``Dict`` observations, which sb3-contrib's CrossQ does
        not offer: see :class:`CrossQDictReplayBuffer`; what an env with invalid-action masks gets) or a subclass of
        :class:`IntegerCrossQPolicy` (for a mixed integer and continuous env the aliases mean
        :class:`MixedCrossQPolicy` and :class:`MixedCrossQMultiInputPolicy`)
    :param env: the environment to learn from (if registered in Gym, can be str)
    :param target_entropy_fraction: target entropy of ``ent_coef="auto"`` as a fraction of the maximum entropy
    :param kwargs: every other parameter of :class:`~sb3_contrib.CrossQ`
    """

    policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": IntegerCrossQPolicy,
        "MultiInputPolicy": IntegerCrossQMultiInputPolicy,
    }
    mixed_policy_aliases: ClassVar[dict[str, type[BasePolicy]]] = {
        "MlpPolicy": MixedCrossQPolicy,
        "MultiInputPolicy": MixedCrossQMultiInputPolicy,
    }
    integer_policy = IntegerCrossQPolicy
    dict_replay_buffer_class = CrossQDictReplayBuffer  # CrossQ's train() concatenates the observations
    policy: IntegerCrossQPolicy

"""Policies for integer-action SAC: SB3's ``SACPolicy`` with an integer actor, nothing else changed."""

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.torch_layers import (
    BaseFeaturesExtractor,
    CombinedExtractor,
    FlattenExtractor,
    NatureCNN,
    create_mlp,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.sac.policies import SACPolicy
from torch import nn

from sb3_intsac.critics import ActionEncoder, attach_one_hot, categorical_critic
from sb3_intsac.distributions import IntegerDistribution
from sb3_intsac.masks import MASK_KEY
from sb3_intsac.spaces import IntegerBox, MixedBox, check_finite, check_finite_box, check_nvec, resolve_categorical

# Keys of SACPolicy's actor arguments that only its Gaussian actor has.
_GAUSSIAN_ACTOR_KEYS = ("use_sde", "log_std_init", "use_expln", "clip_mean")


def resolve_nvec(action_space: spaces.Space, n_bins: int | None = None, nvec: Sequence[int] | None = None) -> np.ndarray:
    """
    Find the number of integers of each action dimension.

    :param action_space: the (Box) action space SAC sees
    :param n_bins: the same number of integers for every dimension of a Box
    :param nvec: one number per dimension
    :return: ``nvec`` as an ``int64`` array
    :raises TypeError: the space is not a Box
    :raises ValueError: no grid given, a grid that contradicts the space, infinite bounds, ``n < 2``
    """
    if not isinstance(action_space, spaces.Box):
        raise TypeError(
            f"integer SAC needs a Box action space (use sb3_intsac.MultiDiscreteToBox for discrete ones), got {action_space}"
        )
    if isinstance(action_space, MixedBox):  # integer and continuous dimensions
        raise TypeError(
            f"{action_space} mixes integer and continuous dimensions: use a mixed policy "
            "(sb3_intsac.MixedSACPolicy, MixedTQCPolicy or MixedCrossQPolicy)"
        )
    if n_bins is not None and nvec is not None:
        raise ValueError("give either n_bins or nvec, not both")
    n_dims = int(np.prod(action_space.shape))
    if len(action_space.shape) != 1:
        raise ValueError(f"integer SAC needs a flat (1-D) Box action space, got shape {action_space.shape}")
    if n_bins is not None:
        nvec = [n_bins] * n_dims
    if isinstance(action_space, IntegerBox):
        if nvec is not None and not np.array_equal(check_nvec(nvec), action_space.nvec):
            raise ValueError(f"the action space carries nvec={action_space.nvec.tolist()}, but {list(nvec)} was given")
        return action_space.nvec
    if nvec is None:
        raise ValueError(
            f"{action_space} does not say how many integers each dimension has: pass policy_kwargs=dict(n_bins=N) "
            "(or nvec=[...]), or wrap the env with sb3_intsac.MultiDiscreteToBox"
        )
    check_finite_box(action_space)
    checked = check_nvec(nvec)
    if len(checked) != n_dims:
        raise ValueError(f"nvec has {len(checked)} entries but the action space has {n_dims} dimensions")
    return checked


class IntegerActor(BasePolicy):
    """
    Actor network for integer SAC: features -> MLP -> ``sum(n_k)`` logits -> :class:`IntegerDistribution`.

    Modelled on SB3's SAC ``Actor`` without its Gaussian layers. Its actions are K grid values in [-1, 1],
    one per integer dimension (not one-hot), so the critic keeps the input size of continuous SAC.

    :param observation_space: Observation space
    :param action_space: Action space (a Box with K dimensions)
    :param net_arch: Network architecture
    :param features_extractor: Network to extract features
    :param features_dim: Number of features
    :param nvec: number of integers of each action dimension
    :param activation_fn: Activation function
    :param gumbel_temperature: temperature of the straight-through Gumbel-Softmax gradient
    :param gumbel_rao_samples: Gumbel draws the straight-through gradient is averaged over (Gumbel-Rao; 1 is STGS)
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    """

    action_space: spaces.Box
    n_continuous = 0  # continuous dimensions after the integer ones (MixedActor: > 0)

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: nn.Module,
        features_dim: int,
        nvec: Sequence[int],
        activation_fn: type[nn.Module] = nn.ReLU,
        gumbel_temperature: float = 1.0,
        gumbel_rao_samples: int = 1,
        normalize_images: bool = True,
    ):
        super().__init__(
            observation_space,
            action_space,
            features_extractor=features_extractor,
            normalize_images=normalize_images,
            squash_output=True,
        )
        self.net_arch = net_arch
        self.features_dim = features_dim
        self.activation_fn = activation_fn
        self.nvec = check_nvec(nvec)
        self.gumbel_temperature = gumbel_temperature
        self.gumbel_rao_samples = gumbel_rao_samples

        self.latent_pi = nn.Sequential(*self._trunk(features_dim, net_arch, activation_fn))
        last_layer_dim = net_arch[-1] if len(net_arch) > 0 else features_dim
        self.action_dist = IntegerDistribution(self.nvec, gumbel_temperature, gumbel_rao_samples)
        self.logits = self.action_dist.proba_distribution_net(last_layer_dim)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(
            dict(
                net_arch=self.net_arch,
                features_dim=self.features_dim,
                activation_fn=self.activation_fn,
                features_extractor=self.features_extractor,
                nvec=self.nvec.tolist(),
                gumbel_temperature=self.gumbel_temperature,
                gumbel_rao_samples=self.gumbel_rao_samples,
            )
        )
        return data

    def _trunk(self, features_dim: int, net_arch: list[int], activation_fn: type[nn.Module]) -> list[nn.Module]:
        """The layers from the features to the heads: SB3's MLP (the hook CrossQ's batch-renormalized actor uses)."""
        return create_mlp(features_dim, -1, net_arch, activation_fn)

    def get_logits(self, obs: PyTorchObs) -> th.Tensor:
        """
        :param obs: observations
        :return: flat logits, shape ``(batch, sum(n_k))``
        """
        features = self.extract_features(obs, self.features_extractor)
        return self.logits(self.latent_pi(features))

    @staticmethod
    def action_mask(obs: PyTorchObs) -> th.Tensor | None:
        """
        The feasible integers of a masked observation (:mod:`sb3_intsac.masks`), else None.

        :param obs: observations; a masked one is a dict with the mask under ``"action_mask"``
        :return: shape ``(batch, sum(n_k))``, 1 where feasible, or None
        """
        return obs.get(MASK_KEY) if isinstance(obs, dict) else None

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self.action_dist.actions_from_params(self.get_logits(obs), deterministic, self.action_mask(obs))

    def action_log_prob(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        actions, log_prob = self.action_dist.log_prob_from_params(self.get_logits(obs), self.action_mask(obs))
        dist = self.action_dist
        assert dist.sampled_one_hot is not None
        return attach_one_hot(actions, dist.sampled_one_hot, dist.log_softmax), log_prob  # for a categorical critic

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        return self(observation, deterministic)


if TYPE_CHECKING:  # for the type checker, the mixin is the actor-critic policy it is combined with
    _ParentPolicy = SACPolicy
else:
    _ParentPolicy = object


class IntegerPolicyMixin(_ParentPolicy):
    """
    What makes an actor-critic policy of the SAC family integer: the grid, an integer actor, the refusal of gSDE.

    Combined with the parent policy (``class IntegerSACPolicy(IntegerPolicyMixin, SACPolicy)``; TQC's and
    CrossQ's the same way), which keeps its critics and optimizers unchanged: only ``make_actor`` builds
    :attr:`actor_class` instead of the Gaussian actor, without the Gaussian's arguments.

    :param observation_space: Observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule (could be constant)
    :param use_sde: must be False: gSDE is a Gaussian exploration scheme and has no meaning for integer actions
    :param n_bins: number of integers of every dimension of a Box action space
    :param nvec: number of integers of each dimension
    :param gumbel_temperature: temperature of the straight-through Gumbel-Softmax gradient (default 1.0)
    :param gumbel_rao_samples: number of Gumbel draws, given the sampled integers, that the straight-through
        gradient is averaged over (Gumbel-Rao, Paulus et al. 2021); 1 (default) is plain STGS
    :param categorical: which integer dimensions are unordered choices, whose one-hot the critic sees instead of
        their grid value (:mod:`sb3_intsac.critics`): ``True`` (all), ``False`` (none: the paper's ordinal
        input), a list of dimension indices, or ``None`` (default) for what the action space says (a
        ``Discrete`` env's one dimension, :func:`~sb3_intsac.spaces.integer_box`; else none)
    :param categorical_expectation: the actor's step on each categorical dimension is the exact expectation over
        its integers instead of the straight-through gradient (:mod:`sb3_intsac.critics`); needs a categorical
        dimension
    :param kwargs: every other parameter of the parent policy
    """

    actor_class: type[IntegerActor] = IntegerActor  # the hook a policy with another integer actor overrides
    actor_kwargs: dict[str, Any]
    device: th.device

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        lr_schedule: Schedule,
        use_sde: bool = False,
        n_bins: int | None = None,
        nvec: Sequence[int] | None = None,
        gumbel_temperature: float = 1.0,
        gumbel_rao_samples: int = 1,
        categorical: bool | Sequence[int] | None = None,
        categorical_expectation: bool = False,
        **kwargs: Any,
    ):
        if use_sde:
            raise ValueError(
                f"use_sde=True is not supported by {type(self).__name__}: gSDE perturbs a Gaussian mean and integer "
                "actions have none; exploration comes from the categorical policy itself"
            )
        gaussian = [key for key in _GAUSSIAN_ACTOR_KEYS[1:] if key in kwargs]
        if gaussian:
            raise TypeError(
                f"{type(self).__name__} got an unexpected keyword argument {gaussian[0]!r}: it is a "
                "parameter of the Gaussian actor, and the integer actor has none"
            )
        if (
            isinstance(observation_space, spaces.Dict)
            and kwargs.get("features_extractor_class", FlattenExtractor) is FlattenExtractor
        ):
            raise TypeError(
                f"{type(self).__name__} takes flat observations, and this one is a Dict "
                f'({list(observation_space.spaces)}): use IntegerMultiInputPolicy ("MultiInputPolicy")'
            )
        # Set before the parent's __init__, which builds the actor through make_actor().
        self.nvec = self._resolve_nvec(action_space, n_bins, nvec)
        self.gumbel_temperature = gumbel_temperature
        self.gumbel_rao_samples = gumbel_rao_samples
        n_continuous = int(getattr(action_space, "n_continuous", 0))
        default = getattr(action_space, "categorical", ())
        self.categorical = resolve_categorical(categorical, len(self.nvec), n_continuous, default)
        if categorical_expectation and not self.categorical:
            raise ValueError(
                "categorical_expectation=True takes the expectation over the integers of the categorical dimensions, "
                "and this policy has none: give categorical=True or the indices of the unordered dimensions"
            )
        self.categorical_expectation = bool(categorical_expectation)
        self.action_encoder = (
            ActionEncoder(self.nvec, self.categorical, n_continuous, expectation=self.categorical_expectation)
            if self.categorical
            else None
        )
        super().__init__(observation_space, action_space, lr_schedule, use_sde=False, **kwargs)

    @staticmethod
    def _resolve_nvec(action_space: spaces.Space, n_bins: int | None, nvec: Sequence[int] | None) -> np.ndarray:
        """The grid of the integer dimensions (:func:`resolve_nvec`; the mixed policy reads it from its space)."""
        return resolve_nvec(action_space, n_bins, nvec)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        for key in _GAUSSIAN_ACTOR_KEYS[1:]:
            data.pop(key, None)
        data.update(
            nvec=self.nvec.tolist(),
            gumbel_temperature=self.gumbel_temperature,
            gumbel_rao_samples=self.gumbel_rao_samples,
            categorical=list(self.categorical),
            categorical_expectation=self.categorical_expectation,
        )
        return data

    def _predict(self, observation: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        check_finite(observation, "observation")  # not "training has diverged": the input is at fault
        return super()._predict(observation, deterministic)

    def integer_actor_kwargs(self) -> dict[str, Any]:
        """What :attr:`actor_class` takes beyond the parent's actor arguments (the hook, with :attr:`actor_class`)."""
        return dict(nvec=self.nvec, gumbel_temperature=self.gumbel_temperature, gumbel_rao_samples=self.gumbel_rao_samples)

    def make_actor(  # type: ignore[override]  # the integer actor, where SB3's policies build their Gaussian one
        self, features_extractor: BaseFeaturesExtractor | None = None
    ) -> IntegerActor:
        actor_kwargs = self._update_features_extractor(self.actor_kwargs, features_extractor)
        for key in _GAUSSIAN_ACTOR_KEYS:
            actor_kwargs.pop(key, None)
        return self.actor_class(**actor_kwargs, **self.integer_actor_kwargs()).to(self.device)

    def make_critic(self, features_extractor: BaseFeaturesExtractor | None = None) -> Any:
        """The parent's critic; with categorical dimensions, sized for and fed their one-hots (:mod:`sb3_intsac.critics`)."""
        if self.action_encoder is None:  # the paper's ordinal input: the parent's critic, untouched
            return super().make_critic(features_extractor)
        critic_kwargs = self.critic_kwargs
        self.critic_kwargs = {**critic_kwargs, "action_space": self.action_encoder.critic_space()}
        try:
            critic = super().make_critic(features_extractor)
        finally:
            self.critic_kwargs = critic_kwargs
        return categorical_critic(critic, self.action_encoder)


class IntegerSACPolicy(IntegerPolicyMixin, SACPolicy):
    """
    SAC policy with an :class:`IntegerActor`; the critics are SB3's ``ContinuousCritic``, unchanged.

    The critic's action input has K entries (one grid value per integer dimension), not ``sum(n_k)`` one-hot
    entries: exactly the input size of continuous SAC on the same env.

    The grid comes from the action space when it carries one (:class:`~sb3_intsac.spaces.IntegerBox`, e.g. from
    :class:`~sb3_intsac.wrappers.MultiDiscreteToBox`), else from ``n_bins`` (the same number of integers for
    every dimension of a Box, on the endpoint grid ``low + a * (high - low) / (n_bins - 1)``) or ``nvec``.

    :param observation_space: Observation space
    :param action_space: Action space
    :param lr_schedule: Learning rate schedule (could be constant)
    :param n_bins: number of integers of every dimension of a Box action space
    :param nvec: number of integers of each dimension
    :param gumbel_temperature: temperature of the straight-through Gumbel-Softmax gradient (default 1.0)
    :param gumbel_rao_samples: Gumbel draws the straight-through gradient is averaged over (1, the default, is STGS)
    :param kwargs: every other parameter of SB3's ``SACPolicy`` (``net_arch``, ``activation_fn``,
        ``features_extractor_class``, ``optimizer_class``, ``n_critics``, ...); ``use_sde`` must be False
    """

    actor: IntegerActor  # type: ignore[assignment]  # SB3's SACPolicy types it as its Gaussian Actor


class IntegerCnnPolicy(IntegerSACPolicy):
    """:class:`IntegerSACPolicy` with SB3's ``NatureCNN`` features extractor, for image observations."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = NatureCNN, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)


class IntegerMultiInputPolicy(IntegerSACPolicy):
    """:class:`IntegerSACPolicy` with SB3's ``CombinedExtractor``, for ``Dict`` observations."""

    def __init__(self, *args: Any, features_extractor_class: type[BaseFeaturesExtractor] = CombinedExtractor, **kwargs: Any):
        super().__init__(*args, features_extractor_class=features_extractor_class, **kwargs)

"""Mixed integer and continuous actions: one box for SAC, one actor with an integer and a Gaussian head.

An action has ``K_int`` integer dimensions (dimension k takes one of ``n_k`` integers) followed by ``K_cont``
continuous ones. SAC sees one flat box of ``K_int + K_cont`` numbers, :class:`MixedBox`, and its critic one
flat action vector of that length (no one-hot)::

    latent     h = MLP(features(s))                                     (one shared trunk)
    integers   x_int  = STGS sample of IntegerDistribution(logits(h))    (grid values, see distributions.py)
    continuous x_cont = tanh(mu(h) + exp(log_std(h)) * eps)              (SB3's SquashedDiagGaussianDistribution)
    action     x = [x_int, x_cont]                                      (K_int + K_cont numbers in [-1, 1])
    log_prob   log pi(x|s) = sum_k log softmax(logits_k)[a_k]
                             + sum_j [log N(u_j; mu_j, std_j) - log(1 - tanh(u_j)^2)]   (tanh correction)

SB3 unscales ``x`` to the box's bounds: ``[0, n_k - 1]`` for an integer dimension (the integer itself) and the
env's ``[low, high]`` for a continuous one. ``target_entropy="auto"`` is the integer part's positive target
``target_entropy_fraction * sum_k log(n_k)`` plus SB3's ``-1`` per continuous dimension.
"""

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.torch_layers import (
    CombinedExtractor,
    NatureCNN,
)
from stable_baselines3.common.type_aliases import PyTorchObs, Schedule
from stable_baselines3.sac.policies import LOG_STD_MAX, LOG_STD_MIN
from torch import nn

from sb3_intsac.critics import attach_one_hot
from sb3_intsac.policies import IntegerActor, IntegerSACPolicy
from sb3_intsac.spaces import MixedBox, check_nvec


class MixedActor(IntegerActor):
    """
    Actor for mixed actions: one trunk, an integer head (:class:`IntegerDistribution`) and a squashed Gaussian head.

    Its actions are ``K_int`` grid values followed by ``K_cont`` values of ``tanh`` of a Gaussian, all in [-1, 1].

    :param observation_space: Observation space
    :param action_space: the :class:`MixedBox`
    :param net_arch: Network architecture of the shared trunk
    :param features_extractor: Network to extract features
    :param features_dim: Number of features
    :param nvec: number of integers of each integer dimension
    :param n_continuous: number of continuous dimensions
    :param activation_fn: Activation function
    :param gumbel_temperature: temperature of the straight-through Gumbel-Softmax gradient
    :param gumbel_rao_samples: Gumbel draws the straight-through gradient is averaged over (1 is STGS)
    :param normalize_images: Whether to normalize images or not, dividing by 255.0
    """

    def __init__(
        self,
        observation_space: spaces.Space,
        action_space: spaces.Box,
        net_arch: list[int],
        features_extractor: nn.Module,
        features_dim: int,
        nvec: Sequence[int],
        n_continuous: int,
        activation_fn: type[nn.Module] = nn.ReLU,
        gumbel_temperature: float = 1.0,
        gumbel_rao_samples: int = 1,
        normalize_images: bool = True,
    ):
        super().__init__(
            observation_space,
            action_space,
            net_arch,
            features_extractor,
            features_dim,
            nvec,
            activation_fn=activation_fn,
            gumbel_temperature=gumbel_temperature,
            gumbel_rao_samples=gumbel_rao_samples,
            normalize_images=normalize_images,
        )
        self.n_continuous = int(n_continuous)
        last_layer_dim = net_arch[-1] if len(net_arch) > 0 else features_dim
        self.continuous_dist = SquashedDiagGaussianDistribution(self.n_continuous)
        self.mu = nn.Linear(last_layer_dim, self.n_continuous)
        self.log_std = nn.Linear(last_layer_dim, self.n_continuous)

    def _get_constructor_parameters(self) -> dict[str, Any]:
        data = super()._get_constructor_parameters()
        data.update(n_continuous=self.n_continuous)
        return data

    def get_params(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor, th.Tensor]:
        """
        :param obs: observations
        :return: flat logits ``(batch, sum(n_k))``, Gaussian mean and clamped log std ``(batch, K_cont)``
        """
        latent = self.latent_pi(self.extract_features(obs, self.features_extractor))
        log_std = th.clamp(self.log_std(latent), LOG_STD_MIN, LOG_STD_MAX)  # SB3's Actor caps it the same way
        return self.logits(latent), self.mu(latent), log_std

    def forward(self, obs: PyTorchObs, deterministic: bool = False) -> th.Tensor:
        logits, mean, log_std = self.get_params(obs)
        x_int = self.action_dist.actions_from_params(logits, deterministic, self.action_mask(obs))
        x_cont = self.continuous_dist.actions_from_params(mean, log_std, deterministic=deterministic)
        return th.cat([x_int, x_cont], dim=-1)

    def action_log_prob(self, obs: PyTorchObs) -> tuple[th.Tensor, th.Tensor]:
        logits, mean, log_std = self.get_params(obs)
        x_int, log_prob_int = self.action_dist.log_prob_from_params(logits, self.action_mask(obs))
        x_cont, log_prob_cont = self.continuous_dist.log_prob_from_params(mean, log_std)  # with the tanh correction
        assert self.action_dist.sampled_one_hot is not None
        actions = attach_one_hot(
            th.cat([x_int, x_cont], dim=-1), self.action_dist.sampled_one_hot, self.action_dist.log_softmax
        )
        return actions, log_prob_int + log_prob_cont


if TYPE_CHECKING:  # for the type checker, the mixin is the integer policy it is combined with
    _ParentPolicy = IntegerSACPolicy
else:
    _ParentPolicy = object


class MixedPolicyMixin(_ParentPolicy):
    """
    What makes an integer policy (:class:`~sb3_intsac.policies.IntegerPolicyMixin`) mixed: the grid and the number
    of continuous dimensions come from the :class:`MixedBox`, and the actor is a :class:`MixedActor`.

    :param observation_space: Observation space
    :param action_space: the :class:`MixedBox`
    :param lr_schedule: Learning rate schedule (could be constant)
    :param kwargs: every other parameter of the integer policy (``n_bins`` and ``nvec`` must agree with the space,
        which carries the grid)
    """

    actor_class: type[IntegerActor] = MixedActor

    def __init__(self, observation_space: spaces.Space, action_space: spaces.Box, lr_schedule: Schedule, **kwargs: Any):
        if not isinstance(action_space, MixedBox):
            raise TypeError(
                f"{type(self).__name__} needs a MixedBox action space (wrap a Tuple or Dict env with "
                f"sb3_intsac.MixedToBox), got {action_space}"
            )
        self.n_continuous = action_space.n_continuous
        super().__init__(observation_space, action_space, lr_schedule, **kwargs)

    @staticmethod
    def _resolve_nvec(action_space: spaces.Space, n_bins: int | None, nvec: Sequence[int] | None) -> np.ndarray:
        assert isinstance(action_space, MixedBox)
        if n_bins is not None or (nvec is not None and not np.array_equal(check_nvec(nvec), action_space.nvec)):
            raise ValueError(f"the action space carries nvec={action_space.nvec.tolist()}: do not pass n_bins or another nvec")
        return action_space.nvec

    def integer_actor_kwargs(self) -> dict[str, Any]:
        return {**super().integer_actor_kwargs(), "n_continuous": self.n_continuous}


class MixedSACPolicy(MixedPolicyMixin, IntegerSACPolicy):
    """
    SAC policy for a :class:`MixedBox` (what :class:`~sb3_intsac.wrappers.MixedToBox` exposes): a
    :class:`MixedActor` and SB3's ``ContinuousCritic``, whose action input is the flat ``K_int + K_cont`` vector.

    :param observation_space: Observation space
    :param action_space: the :class:`MixedBox`
    :param lr_schedule: Learning rate schedule (could be constant)
    :param kwargs: every other parameter of :class:`~sb3_intsac.policies.IntegerSACPolicy` (``n_bins`` and
        ``nvec`` must agree with the space, which carries the grid)
    """

    actor: MixedActor


class MixedCnnPolicy(MixedSACPolicy):
    """:class:`MixedSACPolicy` with SB3's ``NatureCNN`` features extractor, for image observations."""

    def __init__(self, *args: Any, **kwargs: Any):
        kwargs.setdefault("features_extractor_class", NatureCNN)
        super().__init__(*args, **kwargs)


class MixedMultiInputPolicy(MixedSACPolicy):
    """:class:`MixedSACPolicy` with SB3's ``CombinedExtractor``, for ``Dict`` observations."""

    def __init__(self, *args: Any, **kwargs: Any):
        kwargs.setdefault("features_extractor_class", CombinedExtractor)
        super().__init__(*args, **kwargs)

"""The integer law of the actor: a factorized categorical sampled with straight-through Gumbel-Softmax (STGS).

For each action dimension ``k`` the actor outputs logits over ``n_k`` integers. One sample::

    gumbel   G ~ Gumbel(0, 1)                                   (one per logit)
    one_hot  D = onehot(argmax(logits + G))                     (exact in the forward pass)
                 with the gradient of softmax((logits + G) / gumbel_temperature)   (straight-through)
    a_int    a = <[0, 1, ..., n_k - 1], D>                      (one number per dimension, still differentiable)
    action   x = 2 * a / (n_k - 1) - 1                          (the endpoint grid of [-1, 1])
    log_prob log pi(a|s) = sum_k log_softmax(logits_k)[a_k] = sum_k <D_k, log_softmax(logits_k)>

Dimensions may have different sizes (a feeder mixes n=2 capacitors with n=33 regulators): logits are padded to
``max(n_k)`` with a very negative constant so that all dimensions are sampled in one batched op.

Gumbel-Rao (Paulus, Maddison and Krause, ICLR 2021), ``gumbel_rao_samples = R > 1``: the same forward sample, and
the straight-through gradient averaged over R Gumbel draws that all give the sampled integer (the one drawn
above and R - 1 drawn from the law of G given argmax(logits + G) = a)::

    soft     (1/R) sum_r softmax((logits + G_r) / gumbel_temperature),   G_1 = G,  G_r ~ G | argmax = a

a Rao-Blackwellization of STGS: the same expected gradient, a lower variance, no extra network evaluation.
``R = 1`` is plain STGS, bit for bit (the same random numbers are drawn).

Invalid-action masks (:mod:`sb3_intsac.masks`): a masked logit is replaced by the padding constant, so the law
is the softmax renormalized over the feasible integers of each dimension, ``pi(a|s) = exp(l_a) / sum_{j
feasible} exp(l_j)``, and a masked integer has probability exactly 0 in the sample, the mode, the log-probability
and the entropy.
"""

from collections.abc import Sequence
from typing import TypeVar

import numpy as np
import torch as th
from stable_baselines3.common.distributions import Distribution
from torch import nn

from sb3_intsac.spaces import check_nvec, grid_value

SelfIntegerDistribution = TypeVar("SelfIntegerDistribution", bound="IntegerDistribution")

# Logit of a padding entry: exp() of it underflows to exactly 0, yet it stays finite, so 0 * log(0) never occurs.
PAD_LOGIT = -1e9


class IntegerDistribution(Distribution):
    """
    Factorized categorical distribution over integer action dimensions, with a reparametrized STGS sample.

    Actions are grid values in [-1, 1] (see :func:`sb3_intsac.spaces.grid_value`), shape ``(batch, K)``.

    :param nvec: ``[n_1, ..., n_K]``, the number of integers of each dimension (each >= 2)
    :param gumbel_temperature: temperature of the softmax whose gradient the straight-through estimator uses
        (not SAC's Polyak ``tau``); lower is less biased and more variable
    :param gumbel_rao_samples: number R of Gumbel draws the straight-through gradient is averaged over
        (Gumbel-Rao); 1 is plain STGS
    """

    def __init__(self, nvec: Sequence[int] | np.ndarray, gumbel_temperature: float = 1.0, gumbel_rao_samples: int = 1):
        super().__init__()
        if not (np.isfinite(gumbel_temperature) and gumbel_temperature > 0):
            raise ValueError(f"gumbel_temperature must be a positive number, got {gumbel_temperature!r}")
        whole = isinstance(gumbel_rao_samples, (int, np.integer)) and not isinstance(gumbel_rao_samples, bool)
        if not whole or gumbel_rao_samples < 1:
            raise ValueError(f"gumbel_rao_samples must be a whole number >= 1 (1 is STGS), got {gumbel_rao_samples!r}")
        self.nvec = check_nvec(nvec)
        self.gumbel_temperature = float(gumbel_temperature)
        self.gumbel_rao_samples = int(gumbel_rao_samples)
        n_max = int(self.nvec.max())
        self.n = th.as_tensor(self.nvec, dtype=th.float32)  # (K,)
        self.integers = th.arange(n_max, dtype=th.float32)  # [0, 1, ..., n_max - 1]
        self.valid = th.arange(n_max)[None, :] < self.n[:, None]  # (K, n_max): logit j of dimension k exists
        # Position of logit (k, j) in the actor's flat output of sum(n_k) logits (0 where padded).
        self.flat_index = (th.cumsum(self.valid.flatten(), 0).reshape(self.valid.shape) - 1).clamp(min=0)
        self.padded = not bool(self.valid.all())
        self.logits: th.Tensor
        self.log_softmax: th.Tensor
        self.sampled_index: th.Tensor | None = None
        self.sampled_one_hot: th.Tensor | None = None
        self.sampled_log_prob: th.Tensor | None = None

    @property
    def max_entropy(self) -> float:
        """Entropy of the uniform policy, ``sum_k log(n_k)`` nats."""
        return float(np.log(self.nvec).sum())

    @property
    def log_normalizer(self) -> th.Tensor:
        """``log sum_j exp(logits_kj)``, shape ``(batch, K)`` (computed when asked: only Gumbel-Rao needs it)."""
        return th.logsumexp(self.logits, dim=-1)

    def proba_distribution_net(self, latent_dim: int) -> nn.Module:
        """
        The layer that maps the actor's latent features to the ``sum(n_k)`` logits.

        :param latent_dim: size of the last layer of the actor's MLP
        """
        return nn.Linear(latent_dim, int(self.nvec.sum()))

    def _to(self, device: th.device) -> None:
        if self.n.device != device:
            self.n, self.integers, self.valid, self.flat_index = (
                t.to(device) for t in (self.n, self.integers, self.valid, self.flat_index)
            )

    def block_logits(self, logits: th.Tensor) -> th.Tensor:
        """
        Arrange the flat logits in one block per dimension, padded to ``max(n_k)`` with :data:`PAD_LOGIT`.

        :param logits: flat logits, shape ``(batch, sum(n_k))``, dimension after dimension
        :return: shape ``(batch, K, max(n_k))``
        """
        self._to(logits.device)
        if self.padded:
            return th.where(self.valid, logits[..., self.flat_index], PAD_LOGIT)
        return logits.reshape(*logits.shape[:-1], *self.valid.shape)

    def proba_distribution(
        self: SelfIntegerDistribution, logits: th.Tensor, mask: th.Tensor | None = None
    ) -> SelfIntegerDistribution:
        """
        Set the logits.

        :param logits: flat logits, shape ``(batch, sum(n_k))``, dimension after dimension
        :param mask: feasible integers, the same shape (True or 1: feasible), or None for all
        :raises ValueError: some logit is NaN or infinite
        """
        logits = self.block_logits(logits)
        if mask is not None:  # infeasible integers get the padding logit: probability exactly 0
            logits = th.where(self.block_logits(mask.to(logits.dtype)) > 0.5, logits, PAD_LOGIT)
        self.logits = logits  # (batch, K, n_max)
        # log softmax(logits_k) in one fused operation (cheaper forward and backward than logits - logsumexp)
        self.log_softmax = th.log_softmax(logits, dim=-1)  # (batch, K, n_max)
        # NaN or an infinite logit, in one reduction: log_softmax <= 0, so its sum is finite exactly when every
        # entry is (short of an overflow, which only logits beyond about 1e33 can cause)
        if not bool(th.isfinite(self.log_softmax.sum())):
            raise ValueError(
                "the actor produced non-finite logits (NaN or inf) from finite observations: training "
                "has diverged (its weights are not finite, or too large)"
            )
        self.sampled_index = self.sampled_one_hot = self.sampled_log_prob = None
        return self

    def rsample(self) -> th.Tensor:
        """
        Draw integers with STGS and map them onto the grid; gradients reach the logits.

        With ``gumbel_rao_samples = R > 1`` the gradient is the Gumbel-Rao average over R draws given the integers.
        Without a gradient (the target's next actions, the env's) the same integers are drawn from the same
        random numbers, with no straight-through softmax, and the log-probability is read off by index.

        :return: grid actions, shape ``(batch, K)``, exactly on the grid
        """
        logits = self.logits
        uniform = th.rand_like(logits).clamp_(min=th.finfo(logits.dtype).tiny)
        perturbed = logits - uniform.log_().neg_().log_()  # logits + G, G = -log(-log(U)), in place
        index = perturbed.detach().max(dim=-1).indices  # Gumbel-max: an exact sample of softmax(logits)
        one_hot = th.zeros_like(logits).scatter_(-1, index.unsqueeze(-1), 1.0)
        if perturbed.requires_grad:  # straight-through: the forward value of (soft - soft.detach()) is exactly 0
            tempered = perturbed if self.gumbel_temperature == 1.0 else perturbed / self.gumbel_temperature
            soft = th.softmax(tempered, dim=-1)
            if self.gumbel_rao_samples > 1:  # Gumbel-Rao: average with R - 1 more draws that give the same integers
                gumbel_given_index = self.conditional_gumbel(index, self.gumbel_rao_samples - 1)
                soft_given_index = th.softmax((self.logits + gumbel_given_index) / self.gumbel_temperature, dim=-1)
                soft = (soft + soft_given_index.sum(dim=0)) / self.gumbel_rao_samples
            one_hot = one_hot + (soft - soft.detach())
            a_int = one_hot @ self.integers  # <[0, 1, ..., n_k - 1], D>: exactly the sampled integer
            self.sampled_log_prob = (one_hot * self.log_softmax).sum(dim=(-2, -1))  # <D, log_softmax>
        else:
            a_int = index.to(logits.dtype)
            self.sampled_log_prob = self.index_log_prob(index)
        self.sampled_index = index
        self.sampled_one_hot = one_hot
        return grid_value(a_int, self.n)

    def conditional_gumbel(self, index: th.Tensor, n_samples: int) -> th.Tensor:
        """
        Draw Gumbel noise ``G ~ Gumbel(0, 1)`` given ``argmax(logits + G) = index`` (Paulus et al. 2021, appendix).

        The maximum of ``logits + G`` is ``Gumbel(logsumexp(logits))`` whatever the argmax; every other entry is a
        Gumbel with location ``logits_j`` truncated below that maximum. With ``E ~ Exponential(1)``, one per logit::

            maximum      M   = logsumexp(logits) - log(E_a)             (the entry of the sampled integer a)
            others       X_j = -log(exp(-M) + E_j exp(-logits_j))       (j != a; X_j < M)
            gumbel       G   = X - logits

        No gradient flows through the noise (as for the unconditional ``G``).

        :param index: the sampled integers ``a_k``, shape ``(batch, K)``, ``int64``
        :param n_samples: number of draws
        :return: noise, shape ``(n_samples, batch, K, max(n_k))`` (0 at padding entries)
        """
        with th.no_grad():
            logits = self.logits
            uniform = th.rand((n_samples, *logits.shape), dtype=logits.dtype, device=logits.device)
            log_exponential = th.log(-th.log(uniform.clamp_(min=th.finfo(logits.dtype).tiny)))  # log E, E ~ Exp(1)
            chosen = th.zeros_like(logits, dtype=th.bool).scatter_(-1, index.unsqueeze(-1), True)
            log_exponential_chosen = log_exponential.gather(-1, index.expand(n_samples, *index.shape).unsqueeze(-1))
            maximum = self.log_normalizer.unsqueeze(-1) - log_exponential_chosen  # (n_samples, batch, K, 1)
            others = -th.logaddexp(-maximum, log_exponential - logits)
            perturbed = th.where(chosen, maximum, others)
            return th.where(self.valid, perturbed - logits, 0.0)

    def sample(self) -> th.Tensor:
        """Same as :meth:`rsample` (SAC's actor needs the reparametrized sample)."""
        return self.rsample()

    def mode(self) -> th.Tensor:
        """The most likely integer of each dimension, mapped onto the grid, shape ``(batch, K)``."""
        return grid_value(self.logits.max(dim=-1).indices.to(self.n.dtype), self.n)

    def index_log_prob(self, index: th.Tensor) -> th.Tensor:
        """
        ``sum_k log_softmax(logits_k)[a_k]``.

        :param index: integers ``a_k``, shape ``(batch, K)``, ``int64``
        :return: shape ``(batch,)``
        """
        return self.log_softmax.gather(-1, index.unsqueeze(-1)).squeeze(-1).sum(dim=-1)

    def log_prob(self, actions: th.Tensor) -> th.Tensor:
        """
        Log-probability of given grid actions.

        :param actions: grid values, shape ``(batch, K)``
        :return: shape ``(batch,)``
        :raises ValueError: an action is not on the grid
        """
        a_int = th.round((actions + 1) / 2 * (self.n - 1))
        if not bool(th.allclose(grid_value(a_int, self.n), actions, atol=1e-5)) or bool(
            ((a_int < 0) | (a_int > self.n - 1)).any()
        ):
            raise ValueError(f"actions are not on the integer grid of nvec={self.nvec.tolist()}")
        return self.index_log_prob(a_int.long())

    def entropy_per_dimension(self) -> th.Tensor:
        """Analytic entropy of each dimension ``-sum_j p_kj log p_kj``, shape ``(batch, K)``."""
        return -(self.log_softmax.exp() * self.log_softmax).sum(dim=-1)

    def entropy(self) -> th.Tensor:
        """Analytic entropy ``-sum_k sum_j p_kj log p_kj``, shape ``(batch,)``."""
        return self.entropy_per_dimension().sum(dim=-1)

    def actions_from_params(self, logits: th.Tensor, deterministic: bool = False, mask: th.Tensor | None = None) -> th.Tensor:
        """Set the logits (and the mask) and return the mode or an STGS sample, shape ``(batch, K)``."""
        self.proba_distribution(logits, mask)
        return self.get_actions(deterministic=deterministic)

    def log_prob_from_params(self, logits: th.Tensor, mask: th.Tensor | None = None) -> tuple[th.Tensor, th.Tensor]:
        """
        Sample with STGS and return the log-probability of the sample, ``<D, log_softmax(logits)>`` summed over k.

        Its value is exactly ``sum_k log_softmax(logits_k)[a_k]`` (D is exactly one-hot), taken from the sampled
        one-hot, never from the float action. Its gradient has two parts: the one for the fixed integers (zero in
        expectation) and the straight-through part through D, which is what lets SAC's entropy term act on the
        actor (with the first part alone, the policy's entropy collapses whatever the temperature).

        :param logits: flat logits ``(batch, sum(n_k))``
        :param mask: feasible integers ``(batch, sum(n_k))``, or None for all
        :return: grid actions ``(batch, K)`` and their log-probability ``(batch,)``
        """
        actions = self.actions_from_params(logits, mask=mask)
        assert self.sampled_log_prob is not None
        return actions, self.sampled_log_prob

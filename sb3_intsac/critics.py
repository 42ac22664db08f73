"""What the critic sees of an integer action: one grid value per ordinal dimension, a one-hot per categorical one.

The paper's critic input is the inner product ``a_k = <[0, ..., n_k - 1], D_k>`` mapped onto the grid of [-1, 1],
one number per dimension: right for *ordered* integers (a tap, a grid point, a count), where neighbouring
integers have neighbouring values. For an *unordered* choice (which option, which button) that order means
nothing, and the straight-through gradient ``dQ/dD_kj = dQ/dx_k * 2j / (n_k - 1)`` still follows it: it can only
push the policy towards one end of the range. A categorical dimension therefore gives the critic its one-hot::

    ordinal      k:  x_k                         (1 input)
    categorical  k:  D_k = onehot(a_k)           (n_k inputs)
    continuous   j:  the squashed Gaussian value (1 input, a mixed action)

    critic input = [x_ordinal..., D_categorical..., continuous...]      width K_ord + sum_cat n_k + K_cont

For the actor's own sample (the action SAC's actor loss feeds the critic), ``D_k`` is the straight-through
one-hot of :class:`~sb3_intsac.distributions.IntegerDistribution` (exact forward, gradient of the softmax), which
the actor attaches to the action tensor it returns (:func:`attach_one_hot`), so ``dQ/dD_kj`` reaches logit ``j``
itself. For any other action (the replay buffer's, the target's next action) ``D_k`` is the one-hot of its
integer, read off the grid value. The replay buffer keeps storing the grid values: nothing else changes.

With ``expectation=True`` the actor's step on a categorical dimension is the exact expectation over its integers
instead (the local expectation gradient, Titsias and Lazaro-Gredilla 2015; for one dimension, SAC-discrete's actor
step, Christodoulou 2019). The critic's value of the actor's action is then the surrogate::

    Q~(s, a) = Q(s, a) + sum_cat k [ E_k - stop_gradient(E_k) ],   E_k = sum_j p_kj stop_gradient(Q(s, a_{-k}, j))

its forward value is exactly ``Q(s, a)`` of the sample (SB3's losses and targets are unchanged), and its gradient
reaches the logits of dimension k as ``dE_k/dlogits_k = p_kj (Q(s, a_{-k}, j) - E_k)``: towards the integers the
critic values above the policy's mean, at the critic's values on the one-hots it was trained on, not its slope
between them. Cost: ``n_k`` more critic evaluations per categorical dimension for the actor's loss.

:func:`categorical_critic` turns a critic of SB3's shape (``forward(obs, actions)``, ``q1_forward``:
SB3's ``ContinuousCritic``, sb3-contrib's TQC and CrossQ critics) into one that encodes its action input first.
"""

from collections.abc import Sequence
from typing import TYPE_CHECKING, Any

import numpy as np
import torch as th
from gymnasium import spaces
from torch import nn

# The attributes of an action tensor that carry the actor's straight-through one-hot and its log-probabilities,
# both (batch, K_int, max n_k).
_ONE_HOT_ATTRIBUTE = "integer_one_hot"
_LOG_PROBABILITIES_ATTRIBUTE = "integer_log_softmax"


def attach_one_hot(actions: th.Tensor, one_hot: th.Tensor, log_probabilities: th.Tensor | None = None) -> th.Tensor:
    """
    Attach the actor's straight-through one-hot to the action tensor it returns (for the categorical critic).

    :param actions: the actor's actions, shape ``(batch, K_int + K_cont)``
    :param one_hot: the sampled one-hot ``D``, shape ``(batch, K_int, max(n_k))``, with its gradient
    :param log_probabilities: the policy's ``log_softmax(logits)`` of the same shape, with its gradient (what a
        critic with ``expectation=True`` weighs each integer by); None: the straight-through step only
    :return: ``actions`` itself
    """
    setattr(actions, _ONE_HOT_ATTRIBUTE, one_hot)
    setattr(actions, _LOG_PROBABILITIES_ATTRIBUTE, log_probabilities)
    return actions


class ActionEncoder:
    """
    The critic's view of a box action: ordinal grid values as they are, categorical dimensions as one-hots.

    Not a module: it holds no parameter, so a critic's ``state_dict`` keys are those of its parent class.

    :param nvec: ``n_k`` of the integer dimensions, shape ``(K_int,)``
    :param categorical: indices of the categorical dimensions (:func:`~sb3_intsac.spaces.resolve_categorical`)
    :param n_continuous: continuous dimensions after the integer ones
    :param expectation: the actor's step on a categorical dimension is the exact expectation over its integers
        (the module's docstring), not the straight-through gradient
    """

    def __init__(
        self, nvec: Sequence[int] | np.ndarray, categorical: Sequence[int], n_continuous: int = 0, expectation: bool = False
    ):
        self.expectation = bool(expectation)
        self.nvec = np.asarray(nvec, dtype=np.int64)
        self.categorical = tuple(int(k) for k in categorical)
        self.ordinal = tuple(k for k in range(len(self.nvec)) if k not in self.categorical)
        self.n_integer, self.n_continuous = len(self.nvec), int(n_continuous)
        n_cat = self.nvec[list(self.categorical)]
        self.width = len(self.ordinal) + int(n_cat.sum()) + self.n_continuous
        n_max = int(self.nvec.max())
        self._ordinal = th.as_tensor(self.ordinal, dtype=th.int64)
        self._categorical = th.as_tensor(self.categorical, dtype=th.int64)
        self._n_cat = th.as_tensor(n_cat, dtype=th.float32)  # (K_cat,)
        self._integers = th.arange(n_max)  # (max n_k,)
        self._valid = self._integers[None, :] < th.as_tensor(n_cat)[:, None]  # (K_cat, max n_k)

    def critic_space(self) -> spaces.Box:
        """The Box of the critic's action input (only its shape is read: SB3 sizes the first layer by it)."""
        return spaces.Box(-1.0, 1.0, shape=(self.width,), dtype=np.float32)

    def _to(self, device: th.device) -> None:
        if self._valid.device != device:
            self._ordinal, self._categorical, self._n_cat, self._integers, self._valid = (
                t.to(device) for t in (self._ordinal, self._categorical, self._n_cat, self._integers, self._valid)
            )

    def one_hot(self, actions: th.Tensor) -> th.Tensor:
        """
        The one-hots of the categorical dimensions.

        :param actions: box actions, shape ``(batch, K_int + K_cont)``; the actor's own carry their
            straight-through one-hot (:func:`attach_one_hot`), whose gradient is kept
        :return: shape ``(batch, sum_cat n_k)``, dimension after dimension
        """
        self._to(actions.device)
        attached = getattr(actions, _ONE_HOT_ATTRIBUTE, None)
        if attached is not None:
            blocks = attached[:, self._categorical, : self._valid.shape[1]]
        else:  # the one-hot of the integer on the grid: a = (x + 1) / 2 * (n - 1)
            a_int = th.round((actions[:, self._categorical] + 1) / 2 * (self._n_cat - 1))
            blocks = (self._integers == a_int.unsqueeze(-1)).to(actions.dtype)
        return blocks[:, self._valid]

    def __call__(self, actions: th.Tensor) -> th.Tensor:
        """
        :param actions: box actions, shape ``(batch, K_int + K_cont)``
        :return: the critic's input, shape ``(batch, width)``
        """
        self._to(actions.device)
        parts = [actions[:, self._ordinal], self.one_hot(actions), actions[:, self.n_integer :]]
        return th.cat(parts, dim=1)


if TYPE_CHECKING:  # for the type checker, the mixin is the critic it is combined with (SB3's, or TQC's alike)
    from stable_baselines3.common.policies import ContinuousCritic as _ParentCritic
else:
    _ParentCritic = object


class CategoricalCriticMixin(_ParentCritic):
    """
    A critic that encodes its action input with :attr:`action_encoder` before its parent's layers see it; with the
    encoder's ``expectation``, the actor's own action gets the surrogate of the module's docstring.
    """

    action_encoder: ActionEncoder

    def forward(self, obs: Any, actions: th.Tensor) -> Any:
        encoder = self.action_encoder
        log_probabilities = getattr(actions, _LOG_PROBABILITIES_ATTRIBUTE, None)
        if not encoder.expectation or log_probabilities is None or not th.is_grad_enabled():
            return super().forward(obs, encoder(actions))
        one_hot = getattr(actions, _ONE_HOT_ATTRIBUTE).detach()  # the categorical dimensions' step is E_k's alone
        values = super().forward(obs, encoder(attach_one_hot(actions.view_as(actions), one_hot)))
        probabilities = log_probabilities.exp()
        held = actions.detach()
        for k in encoder.categorical:
            expected: Any = None
            for j in range(int(encoder.nvec[k])):
                integer = one_hot.clone()
                integer[:, k] = 0.0
                integer[:, k, j] = 1.0
                with th.no_grad():
                    q = super().forward(obs, encoder(attach_one_hot(held.view_as(held), integer)))
                weight = probabilities[:, k, j]
                term = _each(lambda v, w=weight: _weigh(w, v), q)
                expected = term if expected is None else _each(th.add, expected, term)
            values = _each(lambda v, e: v + e - e.detach(), values, expected)
        return values

    def q1_forward(self, obs: Any, actions: th.Tensor) -> th.Tensor:
        return super().q1_forward(obs, self.action_encoder(actions))


def _weigh(p: th.Tensor, value: th.Tensor) -> th.Tensor:
    """``p`` (batch,) times a critic's output of shape (batch, ...), broadcast over its other axes."""
    return p.reshape(-1, *[1] * (value.dim() - 1)) * value


def _each(function: Any, *outputs: Any) -> Any:
    """``function`` element by element on critic outputs of one structure: a tensor (TQC's) or a tuple (SB3's)."""
    if isinstance(outputs[0], tuple):
        return tuple(function(*parts) for parts in zip(*outputs, strict=True))
    return function(*outputs)


_CATEGORICAL_CLASSES: dict[type[nn.Module], type[nn.Module]] = {}  # one subclass per critic class


def _categorical_class(critic_class: type[nn.Module]) -> type[nn.Module]:
    if critic_class not in _CATEGORICAL_CLASSES:
        name = f"Categorical{critic_class.__name__}"
        _CATEGORICAL_CLASSES[critic_class] = type(name, (CategoricalCriticMixin, critic_class), {})
    return _CATEGORICAL_CLASSES[critic_class]


def categorical_critic(critic: nn.Module, encoder: ActionEncoder) -> nn.Module:
    """
    Make a critic built for the encoder's input width (:meth:`ActionEncoder.critic_space`) take box actions.

    The critic keeps its class's layers and ``state_dict`` keys; only its ``forward`` and ``q1_forward`` encode
    the action first.

    :param critic: a critic of SB3's shape, built with ``action_space=encoder.critic_space()``
    :param encoder: the action encoder
    :return: the same object
    """
    critic.__class__ = _categorical_class(type(critic))
    critic.action_encoder = encoder  # type: ignore[assignment]  # a plain attribute, not a submodule
    return critic

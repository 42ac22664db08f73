"""
What a trained integer model's critic says about the integers, and where its actor's step goes: the measurements
the probes share (:mod:`benchmarks.probes.critic_probe`, :mod:`benchmarks.probes.identity`,
:mod:`benchmarks.probes.exploration`).
"""

from collections.abc import Callable
from typing import Any

import numpy as np
import torch as th

from sb3_intsac.critics import attach_one_hot
from sb3_intsac.spaces import grid_value


def straight_through_step(q: Callable[[Any, Any], Any], model: Any, observations: Any, n_samples: int = 16) -> np.ndarray:
    """
    Where the actor's step moves the logits: ``dQ(s, a)/dlogits`` at the actor's own STGS samples (their one-hots
    and log-probabilities attached for a categorical critic, :func:`sb3_intsac.critics.attach_one_hot`: the
    straight-through gradient, or with ``categorical_expectation`` the exact expectation's), averaged over
    ``n_samples`` samples. The actor's loss is ``alpha log pi - Q``, so a plain gradient step raises the logits in
    proportion to it: its largest entry is the integer the critic's part of the step favours.

    :param q: the critic's value to follow: ``(observations (B, ...), actions (B, K))`` to shape ``(B,)``
    :param model: an integer SAC-family model
    :param observations: the states as the model sees them, a tensor of shape ``(B, ...)``
    :param n_samples: STGS samples to average, > 0
    :return: shape ``(B, K, max(n_k))``, one block per dimension; a dimension's padding beyond its ``n_k`` integers
        holds :data:`sb3_intsac.distributions.PAD_LOGIT` (never the largest)
    """
    dist = model.actor.action_dist
    gradient = th.zeros(len(observations), int(np.sum(model.policy.nvec)))
    for _ in range(n_samples):
        logits = model.actor.get_logits(observations).detach().requires_grad_(True)
        actions, _ = dist.log_prob_from_params(logits)
        value = q(observations, attach_one_hot(actions, dist.sampled_one_hot, dist.log_softmax)).sum()
        gradient += th.autograd.grad(value, logits)[0]
    return dist.block_logits(gradient / n_samples).numpy()


def integer_sweep(
    q: Callable[[Any, Any], Any],
    observations: Any,
    policy: np.ndarray,
    nvec: np.ndarray,
    step: np.ndarray | None = None,
) -> list[dict[str, Any]]:
    """
    Per action dimension, on each given state: the critic's Q over the dimension's integers (the other dimensions
    at the policy's integers), and where the straight-through gradient at the policy's action points.

    The actor's gradient from the critic reaches dimension k's integer through ``dQ/da_k`` at the action taken: it
    moves probability to higher integers where that slope is positive. A slope that points away from the integer
    the critic itself values most, or a critic that barely tells the integers apart, leaves the actor where it is
    (or walks it to an end of the grid).

    :param q: the critic's soft value, ``min_i Q_i(s, a)``: ``(observations (B, ...), grid actions (B, K))`` to
        shape ``(B,)``, differentiable in the actions
    :param observations: the states as the model sees them, a tensor of shape ``(B, ...)``
    :param policy: the policy's integers on those states (its argmax), shape ``(B, K)``
    :param nvec: ``n_k``, shape ``(K,)``
    :param step: the actor's straight-through step on the logits on those states (:func:`straight_through_step`),
        shape ``(B, K, max(n_k))``; None: not reported
    :return: per dimension: ``dimension``, ``n``, ``spread`` (the mean over states of max - min of Q over the
        integers), ``gain`` (the mean of the best integer's Q - the policy's), ``policy_is_best``,
        ``best_at_an_end`` and ``policy_at_an_end`` (fractions of the states: the critic's best integer is the
        policy's; it is 0 or n - 1; the policy's is), ``slope_toward_best`` (of the states where the best is not
        the policy's: the fraction where ``dQ/da_k`` at the policy's action has the sign of best - policy); with
        ``step``, ``step_toward_best`` (the fraction of the states where the step raises the critic's best integer's
        logit most)
    """
    policy = np.asarray(policy, dtype=np.int64)
    grid = th.as_tensor(nvec, dtype=th.float32)
    taken = th.as_tensor(grid_value(policy.astype(np.float32), nvec.astype(np.float32))).requires_grad_(True)
    q(observations, taken).sum().backward()
    slope = taken.grad.numpy()
    states = np.arange(len(policy))
    rows = []
    for k, n in enumerate(np.asarray(nvec, dtype=np.int64)):
        held = np.repeat(policy[None].astype(np.float32), n, 0)  # (n, B, K)
        held[:, :, k] = np.arange(n, dtype=np.float32)[:, None]
        with th.no_grad():
            values = (
                q(
                    observations.repeat(int(n), *[1] * (observations.dim() - 1)),
                    grid_value(th.as_tensor(held.reshape(-1, len(nvec))), grid),
                )
                .numpy()
                .reshape(int(n), -1)
            )
        best = values.argmax(0)
        off = best != policy[:, k]
        toward = np.sign(slope[off, k]) == np.sign(best[off] - policy[off, k])
        rows.append(
            dict(
                dimension=k,
                n=int(n),
                spread=float((values.max(0) - values.min(0)).mean()),
                gain=float((values.max(0) - values[policy[:, k], states]).mean()),
                policy_is_best=float(1 - off.mean()),
                best_at_an_end=float(np.isin(best, (0, n - 1)).mean()),
                policy_at_an_end=float(np.isin(policy[:, k], (0, n - 1)).mean()),
                slope_toward_best=float(toward.mean()) if off.any() else None,
            )
        )
        if step is not None:
            rows[-1]["step_toward_best"] = float((step[:, k, : int(n)].argmax(-1) == best).mean())
    return rows

"""
n-step returns for ``Dict`` observations: what SB3's ``NStepReplayBuffer`` does for flat ones.

SB3 sets up n-step returns (``n_steps > 1``) only for flat observations (it asserts ``n_steps == 1`` for a
``Dict`` observation space). An env with invalid-action masks has ``Dict`` observations
(:mod:`sb3_intsac.masks`), so a masked env would lose the n-step return of its entry. For a transition
``t`` of the buffer, SB3's n-step sample is

    R_t = sum_{i=0}^{m-1} gamma^i r_{t+i},    next observation s_{t+m},    discount gamma^m,

with ``m`` the number of steps up to and including the first done or time-out among ``t .. t+n-1`` (``n`` if
none); the critic's target is ``R_t + discount * (1 - done) * V(s_{t+m})``. :class:`DictNStepReplayBuffer` is
SB3's ``NStepReplayBuffer`` on the storage of SB3's ``DictReplayBuffer``: the n-step arithmetic is SB3's own, and
only the observations are read key by key (:class:`KeyedRows`).
"""

from typing import Any

import numpy as np
from stable_baselines3.common.buffers import DictReplayBuffer, NStepReplayBuffer
from stable_baselines3.common.type_aliases import DictReplayBufferSamples
from stable_baselines3.common.vec_env import VecNormalize


class KeyedRows(dict):
    """
    The arrays of a ``Dict`` observation, one per key, each of shape ``(buffer_size, n_envs, *key_shape)``.

    ``rows[key]`` is the key's array (what ``DictReplayBuffer.add`` writes into); ``rows[index]`` for any other
    index (the ``(rows, envs)`` index arrays of ``NStepReplayBuffer``) is ``{key: array[index]}``, the batch of
    observations at those rows, shape ``(batch, *key_shape)`` per key.
    """

    def __getitem__(self, index: Any) -> Any:
        if isinstance(index, str):
            return super().__getitem__(index)
        return {key: array[index] for key, array in self.items()}


class DictNStepReplayBuffer(NStepReplayBuffer, DictReplayBuffer):
    """
    SB3's ``NStepReplayBuffer`` for ``Dict`` observations (the equations in the module docstring).

    :param args: ``DictReplayBuffer``'s (buffer size, observation space, action space, device, ``n_envs``, ...)
    :param n_steps: the number of rewards in a return, ``n``
    :param gamma: the discount
    :param kwargs: ``DictReplayBuffer``'s
    """

    observations: KeyedRows
    next_observations: KeyedRows

    def __init__(self, *args: Any, n_steps: int = 3, gamma: float = 0.99, **kwargs: Any):
        super().__init__(*args, n_steps=n_steps, gamma=gamma, **kwargs)  # NStepReplayBuffer's, on DictReplayBuffer
        self.observations = KeyedRows(self.observations)
        self.next_observations = KeyedRows(self.next_observations)

    def to_torch(self, array: Any, copy: bool = True) -> Any:
        """SB3's, key by key for a ``Dict`` observation's batch."""
        convert = super().to_torch
        if isinstance(array, dict):
            return {key: convert(value, copy) for key, value in array.items()}
        return convert(array, copy)

    def _get_samples(  # type: ignore[override]  # as DictReplayBuffer's
        self, batch_inds: np.ndarray, env: VecNormalize | None = None
    ) -> DictReplayBufferSamples:
        """
        ``NStepReplayBuffer``'s n-step sample of the rows ``batch_inds`` (shape ``(batch,)``).

        :return: observations and next observations (a dict of tensors ``(batch, *key_shape)``), actions
            ``(batch, action_dim)``, the n-step returns, dones and discounts ``(batch, 1)``
        """
        samples = NStepReplayBuffer._get_samples(self, batch_inds, env)
        return DictReplayBufferSamples(*samples)  # type: ignore[arg-type]  # its observations are dicts here


def end_stored_episodes(buffer: Any) -> None:
    """
    Mark the last stored transition of each env as the end of what is stored: a time-out where it is no terminal.

    A run that goes on from a saved replay buffer (a checkpoint, the launcher's ``-i``) starts a new episode, so the
    transition stored next does not follow the last one stored. Without the mark an n-step return
    (``n_steps > 1``) would run across the two, into the next episode's rewards and observations; a time-out ends
    it there, and a one-step target (which bootstraps from the stored next observation) is unchanged. SB3 makes the
    same mark, for the time of one sample, at ``pos - 1``; this one stays. A terminal stays a terminal.

    :param buffer: an SB3 replay buffer (``ReplayBuffer``, ``DictReplayBuffer`` or their n-step variants)
    """
    if buffer.size() == 0:
        return
    last = (buffer.pos - 1) % buffer.buffer_size
    buffer.timeouts[last] = np.logical_or(buffer.timeouts[last], np.logical_not(buffer.dones[last]))

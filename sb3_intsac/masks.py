"""Invalid-action masks for the integer actor, in sb3-contrib's convention.

An env that has masks exposes ``action_masks()``: a flat boolean array of ``sum(n_k)`` entries, the integers of
dimension 1, then those of dimension 2, ... (True: feasible), found through wrappers the way sb3-contrib's
``MaskablePPO`` finds it (``sb3_contrib.common.maskable.utils``); sb3-contrib's ``ActionMasker`` gives an env
the method from a function.

The integer algorithms carry the mask inside the observation: :class:`ActionMaskObservation` turns the env's
observation into a ``Dict`` with the mask under :data:`MASK_KEY`, computed after every reset and step (so the
final observation of an episode carries its own mask, before the VecEnv resets). The replay buffer then keeps
the mask of every state and next state with no buffer of its own (SB3's ``DictReplayBuffer``, its save and
load), the actor reads it from the observation it is given (the current state's in the actor loss and the
entropy, the next state's in the soft target), and ``predict`` takes it from the observation or from
``action_masks=``. Masked logits are set to a very negative constant, so a masked integer has probability
exactly 0: never sampled, never predicted, no entropy, no weight in the soft target.
"""

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from sb3_contrib.common.maskable.utils import EXPECTED_METHOD_NAME, is_masking_supported
from stable_baselines3.common.utils import is_vectorized_observation

from sb3_intsac.spaces import MixedLayout, integer_space_nvec, mask_blocks

MASK_KEY = "action_mask"  # the key of the mask in a masked observation
OBSERVATION_KEY = "observation"  # the key of a non-Dict env's own observation


def check_mask(mask: np.ndarray, nvec: np.ndarray, where: str) -> np.ndarray:
    """
    A mask as a boolean array, checked: ``sum(n_k)`` entries (per env for a batch), at least one feasible integer
    in every dimension.

    :param mask: the flat mask, shape ``(sum(n_k),)`` or ``(batch, sum(n_k))``
    :param nvec: the number of integers of each dimension
    :param where: what the mask belongs to, for the error message (e.g. "after step 12")
    :return: the mask, ``bool``
    :raises ValueError: another length, entries other than booleans or 0 and 1 (0.5 or -1 would read as feasible
        here and as masked, or the reverse, elsewhere), or a dimension with every integer masked
    """
    mask = np.asarray(mask)
    total = int(np.sum(nvec))
    if mask.shape[-1:] != (total,) or mask.ndim > 2:
        raise ValueError(
            f"action mask {where} has shape {mask.shape}, expected ({total},): one entry per integer "
            f"of each dimension (nvec={np.asarray(nvec).tolist()})"
        )
    if mask.dtype != bool:
        if not (np.issubdtype(mask.dtype, np.number) and np.isin(mask, (0, 1)).all()):
            odd = np.unique(mask[~np.isin(mask, (0, 1))])[:5].tolist() if np.issubdtype(mask.dtype, np.number) else []
            raise ValueError(
                f"action mask {where} must be boolean or 0 and 1 (True/1 feasible), got dtype "
                f"{mask.dtype}{' with values ' + str(odd) if odd else ''}"
            )
    mask = mask.astype(bool)
    for k, block in enumerate(mask_blocks(mask, nvec)):
        if not np.all(block.any(axis=-1)):
            raise ValueError(
                f"action mask {where} leaves no feasible integer in dimension {k} (its {nvec[k]} integers are all masked)"
            )
    return mask


def has_action_masks(env: Any) -> bool:
    """Whether the env (a gym env, through its wrappers, or a VecEnv) exposes ``action_masks()``."""
    return is_masking_supported(env)


def is_masked_space(space: spaces.Space) -> bool:
    """Whether an observation space is that of :class:`ActionMaskObservation` (a ``Dict`` with the mask key)."""
    return isinstance(space, spaces.Dict) and MASK_KEY in space.spaces


def unmasked_keys(space: spaces.Dict) -> list[str]:
    """
    The keys of a masked observation space (:func:`is_masked_space`) that hold the env's own observation: all
    but :data:`MASK_KEY`. What ``VecNormalize`` normalizes (``norm_obs_keys``): the mask is 0/1 flags that the
    policy reads as they are (and ``VecNormalize`` refuses a ``MultiBinary`` key).

    :param space: a masked observation space
    :raise ValueError: the space has no mask key
    """
    if not is_masked_space(space):
        raise ValueError(f"not a masked observation space (a Dict with the key {MASK_KEY!r}): {space}")
    return [key for key in space.spaces if key != MASK_KEY]


def needs_mask_observation(env: Any) -> bool:
    """Whether the env has action masks that its observation does not carry yet: it wants :class:`ActionMaskObservation`."""
    return has_action_masks(env) and not is_masked_space(env.observation_space)


class ActionMaskObservation(gym.Wrapper):
    """
    The env's observation with its action mask: a ``Dict`` with the mask under :data:`MASK_KEY` (``MultiBinary``)
    and the env's observation (its keys, for a ``Dict`` observation; under :data:`OBSERVATION_KEY` otherwise).

    :param env: an env with a ``Discrete``, flat ``MultiDiscrete`` or mixed ``Tuple``/``Dict`` action space (the
        mask covers its integers) that exposes ``action_masks()`` (itself or through a wrapper, e.g. sb3-contrib's
        ``ActionMasker``)
    :raises TypeError: no ``action_masks()``, or another action space
    """

    def __init__(self, env: gym.Env):
        super().__init__(env)
        if not has_action_masks(env):
            raise TypeError(f"{env} has no {EXPECTED_METHOD_NAME}() method (sb3_contrib's ActionMasker adds one)")
        space = env.action_space
        if isinstance(space, (spaces.Tuple, spaces.Dict)):
            self.nvec = MixedLayout(space).nvec
        else:
            self.nvec = integer_space_nvec(space)[0]
        inner = env.observation_space
        entries = dict(inner.spaces) if isinstance(inner, spaces.Dict) else {OBSERVATION_KEY: inner}
        if MASK_KEY in entries:
            raise ValueError(f"the observation already has a key {MASK_KEY!r}")
        self.observation_space = spaces.Dict({**entries, MASK_KEY: spaces.MultiBinary(int(self.nvec.sum()))})
        self.steps = 0

    def observation(self, observation: Any) -> dict[str, Any]:
        """The env's observation with the current mask."""
        where = "at reset" if self.steps == 0 else f"after step {self.steps} of the episode"
        mask = check_mask(self.env.get_wrapper_attr(EXPECTED_METHOD_NAME)(), self.nvec, where)
        entries = dict(observation) if isinstance(observation, dict) else {OBSERVATION_KEY: observation}
        return {**entries, MASK_KEY: mask.astype(np.int8)}

    def reset(self, **kwargs: Any) -> tuple[dict[str, Any], dict[str, Any]]:
        observation, info = self.env.reset(**kwargs)
        self.steps = 0
        return self.observation(observation), info

    def step(self, action: Any) -> tuple[dict[str, Any], Any, bool, bool, dict[str, Any]]:
        observation, reward, terminated, truncated, info = self.env.step(action)
        self.steps += 1
        return self.observation(observation), reward, terminated, truncated, info

    def action_masks(self) -> np.ndarray:
        """The env's current mask (checked)."""
        return check_mask(self.env.get_wrapper_attr(EXPECTED_METHOD_NAME)(), self.nvec, "now")


def check_batch_sizes(observation: Any, mask: np.ndarray, space: spaces.Dict) -> None:
    """
    Check that ``predict`` got one mask per observation: a batch of ``n`` observations takes masks of shape
    ``(n, sum(n_k))``, one observation one mask (or a batch of one).

    :param observation: the env's own observation (a dict of arrays for a ``Dict`` observation), one or a batch
    :param mask: the flat mask, one or a batch (:func:`check_mask`)
    :param space: the masked observation space (:func:`is_masked_space`)
    :raises ValueError: naming both batch sizes
    """
    keys = unmasked_keys(space)
    key = OBSERVATION_KEY if OBSERVATION_KEY in keys else keys[0]
    own = np.asarray(observation[key] if isinstance(observation, dict) else observation)
    observations = own.shape[0] if is_vectorized_observation(own, space[key]) else 1
    masks = mask.shape[0] if mask.ndim == 2 else 1
    if observations != masks:
        raise ValueError(
            f"predict got {observations} observations and {masks} masks: give one mask per observation "
            f"(shape ({observations}, {mask.shape[-1]}) for this batch)"
        )


def masked_observation(observation: Any, action_masks: Any) -> dict[str, Any]:
    """
    The observation a masked model takes, from the env's own observation and its mask (what ``predict`` builds
    from ``action_masks=``).

    :param observation: the env's observation (a dict of arrays for a ``Dict`` observation), one or a batch
    :param action_masks: the flat mask, one or a batch
    """
    entries = dict(observation) if isinstance(observation, dict) else {OBSERVATION_KEY: observation}
    return {**entries, MASK_KEY: np.asarray(action_masks).astype(np.int8)}

"""Wrappers between integer action spaces and the integer box that SAC sees.

- :class:`MultiDiscreteToBox`: a ``MultiDiscrete`` or ``Discrete`` env seen through an :class:`IntegerBox`.
- :class:`VecMultiDiscreteToBox`: the same for a ``VecEnv``.
- :class:`Discretize`: a ``Box`` env seen as ``MultiDiscrete`` on the endpoint grid ``low + a * (high - low) / (N - 1)``.
- :class:`MixedToBox` / :class:`VecMixedToBox`: a ``Tuple``/``Dict`` env of integer and continuous entries seen
  through one :class:`~sb3_intsac.mixed.MixedBox` (integers first, then continuous values).

``MultiDiscreteToBox(Discretize(env, 17))`` is the reference experiments' d17 setting; ``Discretize(env, 17)`` alone
is the same grid for algorithms that take ``MultiDiscrete`` actions (PPO).
"""

from collections.abc import Sequence
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from sb3_intsac.mixed import MixedBox
from sb3_intsac.spaces import IntegerBox, as_integers, check_finite_box, check_nvec

IntegerSpace = spaces.Discrete | spaces.MultiDiscrete


def integer_space_nvec(space: spaces.Space) -> tuple[np.ndarray, np.ndarray]:
    """
    The grid of a ``Discrete`` or flat ``MultiDiscrete`` space.

    :return: ``nvec`` and ``start`` (the space's value for integer 0), both 1-D ``int64``
    :raises TypeError: any other space
    """
    if isinstance(space, spaces.Discrete):
        return check_nvec([space.n]), np.array([space.start], dtype=np.int64)
    if isinstance(space, spaces.MultiDiscrete):
        if space.nvec.ndim != 1:
            raise TypeError(f"only flat (1-D) MultiDiscrete action spaces are supported, got nvec shape {space.nvec.shape}")
        return check_nvec(space.nvec), np.asarray(space.start, dtype=np.int64)
    raise TypeError(f"expected a Discrete or MultiDiscrete action space, got {space}")


def box_to_integer_action(action: np.ndarray, space: IntegerSpace) -> np.ndarray | int:
    """
    Map actions of the :class:`IntegerBox` (integers ``0..n_k-1`` as floats) to the exact actions of ``space``.

    :param action: shape ``(K,)`` or ``(batch, K)``
    :param space: the original ``Discrete`` or ``MultiDiscrete`` space
    :return: an ``int`` (one ``Discrete`` action), an array ``(batch,)`` of them, or ``MultiDiscrete`` arrays
    :raises ValueError: an action off the integer grid or out of range
    """
    nvec, start = integer_space_nvec(space)
    a_int = as_integers(action, nvec) + start
    if isinstance(space, spaces.Discrete):
        return int(a_int[0]) if a_int.ndim == 1 else a_int[..., 0]
    return a_int.astype(space.dtype)


class MultiDiscreteToBox(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """
    Expose a ``MultiDiscrete`` or ``Discrete`` env through an :class:`IntegerBox` over ``[0, n_k - 1]``.

    Incoming actions are mapped back to the exact integers the env expects (``start`` offsets included);
    anything off the grid or out of range raises ``ValueError`` instead of being rounded.

    :param env: env with a ``Discrete`` or flat ``MultiDiscrete`` action space
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        nvec, _ = integer_space_nvec(env.action_space)
        self.action_space = IntegerBox(nvec)

    def action(self, action: np.ndarray) -> np.ndarray | int:
        """One action of the :class:`IntegerBox` (shape ``(K,)``) as the env's own action."""
        if np.shape(action) != self.action_space.shape:  # a batch belongs to VecMultiDiscreteToBox
            raise ValueError(f"action has shape {np.shape(action)}, expected {self.action_space.shape} (one action "
                             "of this env; for a batch of envs wrap the VecEnv with VecMultiDiscreteToBox)")
        return box_to_integer_action(action, self.env.action_space)


class VecMultiDiscreteToBox(VecEnvWrapper):
    """
    :class:`MultiDiscreteToBox` for a ``VecEnv`` whose action space is ``Discrete`` or ``MultiDiscrete``.

    :param venv: the vectorized env
    """

    def __init__(self, venv: VecEnv):
        nvec, _ = integer_space_nvec(venv.action_space)
        super().__init__(venv, action_space=IntegerBox(nvec))

    def step_async(self, actions: np.ndarray) -> None:
        self.venv.step_async(box_to_integer_action(np.asarray(actions).reshape(self.num_envs, -1), self.venv.action_space))

    def step_wait(self) -> VecEnvStepReturn:
        return self.venv.step_wait()

    def reset(self):  # type: ignore[no-untyped-def]
        return self.venv.reset()


class Discretize(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """
    Turn a ``Box`` env into a ``MultiDiscrete`` one with ``n_bins`` points per dimension on the endpoint grid.

    Integer ``a_k`` becomes ``low_k + a_k * (high_k - low_k) / (n_bins_k - 1)``: both bounds are reachable
    (unlike gymnasium's ``DiscretizeAction``, which uses bin centres).

    :param env: env with a flat, bounded ``Box`` action space
    :param n_bins: points per dimension, one number for all or one per dimension (each >= 2)
    """

    def __init__(self, env: gym.Env, n_bins: int | Sequence[int] = 17):
        gym.utils.RecordConstructorArgs.__init__(self, n_bins=n_bins)
        gym.ActionWrapper.__init__(self, env)
        box = env.action_space
        if not isinstance(box, spaces.Box) or len(box.shape) != 1:
            raise TypeError(f"Discretize needs a flat Box action space, got {box}")
        check_finite_box(box)
        nvec = check_nvec(np.broadcast_to(n_bins, box.shape) if np.ndim(n_bins) == 0 else n_bins)
        if nvec.shape != box.shape:
            raise ValueError(f"n_bins has {len(nvec)} entries but the action space has {box.shape[0]} dimensions")
        self.n_bins = nvec
        self.action_space = spaces.MultiDiscrete(nvec)

    def action(self, action: np.ndarray) -> np.ndarray:
        a_int = np.asarray(action)
        if not self.action_space.contains(a_int.astype(self.action_space.dtype)) or np.any(a_int != np.round(a_int)):
            raise ValueError(f"action {a_int.tolist()} is not in {self.action_space}")
        box = self.env.action_space
        low, high = box.low.astype(np.float64), box.high.astype(np.float64)
        value = low + (high - low) * (a_int / (self.n_bins - 1))
        return np.clip(value, low, high).astype(box.dtype)


# ---------------------------------------------------------------------------------------------------------------
# Mixed integer and continuous actions: Tuple / Dict -> one box

MixedSpace = spaces.Tuple | spaces.Dict


class MixedLayout:
    """
    Where each entry of a flat ``Tuple`` or ``Dict`` action space goes in the box SAC sees.

    Integer entries (``Discrete``, flat ``MultiDiscrete``) come first, in the order of the space, then the
    continuous ones (flat, bounded ``Box``), in the order of the space.

    :param space: a ``Tuple`` or flat ``Dict`` of ``Discrete``, ``MultiDiscrete`` and ``Box`` spaces
    :raises TypeError: another space, a nested one, or one without any integer entry
    :raises ValueError: a ``Box`` entry with infinite bounds
    """

    def __init__(self, space: MixedSpace):
        if not isinstance(space, (spaces.Tuple, spaces.Dict)):
            raise TypeError(f"expected a Tuple or Dict action space, got {space}")
        self.space = space
        self.keys = list(space.spaces.keys()) if isinstance(space, spaces.Dict) else list(range(len(space.spaces)))
        self.integer_keys, self.continuous_keys = [], []
        nvec, start, low, high = [], [], [], []
        for key in self.keys:
            entry = space[key]
            if isinstance(entry, (spaces.Discrete, spaces.MultiDiscrete)):
                entry_nvec, entry_start = integer_space_nvec(entry)
                self.integer_keys.append(key)
                nvec.append(entry_nvec)
                start.append(entry_start)
            elif isinstance(entry, spaces.Box) and len(entry.shape) == 1:
                check_finite_box(entry)
                self.continuous_keys.append(key)
                low.append(entry.low.astype(np.float32))
                high.append(entry.high.astype(np.float32))
            else:
                raise TypeError(
                    f"entry {key!r} of {space} is {entry}: a mixed action space may only hold Discrete, flat "
                    "MultiDiscrete and flat Box entries"
                )
        if not nvec:
            raise TypeError(f"{space} has no integer entry: use SB3's SAC for continuous actions")
        self.nvec, self.start = np.concatenate(nvec), np.concatenate(start)
        self.low = np.concatenate(low) if low else np.zeros(0, np.float32)
        self.high = np.concatenate(high) if high else np.zeros(0, np.float32)
        self.n_integer, self.n_continuous = len(self.nvec), len(self.low)
        # Slices of the flat box, entry by entry
        self.slices: dict[Any, slice] = {}
        position = 0
        for key in self.integer_keys + self.continuous_keys:
            size = 1 if isinstance(space[key], spaces.Discrete) else int(space[key].shape[0])
            self.slices[key] = slice(position, position + size)
            position += size

    def box(self) -> spaces.Box:
        """:class:`~sb3_intsac.mixed.MixedBox` (an :class:`IntegerBox` when there is no continuous entry)."""
        if self.n_continuous == 0:
            return IntegerBox(self.nvec)
        return MixedBox(self.nvec, self.low, self.high)

    def to_space(self, action: np.ndarray) -> tuple | dict:
        """
        Map one box action (integers ``0..n_k - 1`` then continuous values, as floats) to an action of the space.

        :param action: shape ``(K_int + K_cont,)``
        :return: a tuple or dict, entry by entry, of the space's own types (``np.int64``, int arrays, float arrays)
        :raises ValueError: an integer off the grid, a continuous value outside its bounds, a wrong shape
        """
        action = np.asarray(action)
        if action.shape != (self.n_integer + self.n_continuous,):
            size = self.n_integer + self.n_continuous
            raise ValueError(f"action has shape {action.shape}, expected ({size},) for {self.space}")
        integers = as_integers(action[: self.n_integer], self.nvec) + self.start
        continuous = np.asarray(action[self.n_integer :], dtype=np.float64)
        scale = np.maximum(1.0, np.abs(self.high.astype(np.float64)) + np.abs(self.low.astype(np.float64)))
        outside = ~np.isfinite(continuous) | (continuous < self.low - 1e-6 * scale)
        outside |= continuous > self.high + 1e-6 * scale
        if np.any(outside):
            bounds = f"[{self.low.tolist()}, {self.high.tolist()}]"
            raise ValueError(f"continuous action {continuous.tolist()} is outside {bounds}")
        entries = {}
        for key in self.integer_keys:
            entry, values = self.space[key], integers[self.slices[key]]
            # a Discrete entry as the space's own scalar (np.int64, as Discrete.sample() gives it)
            discrete = isinstance(entry, spaces.Discrete)
            entries[key] = entry.dtype.type(values[0]) if discrete else values.astype(entry.dtype)
        for key in self.continuous_keys:
            entry, values = self.space[key], action[self.slices[key]]
            entries[key] = np.clip(values, entry.low, entry.high).astype(entry.dtype)  # float32 rounding only
        if isinstance(self.space, spaces.Dict):
            return {key: entries[key] for key in self.keys}
        return tuple(entries[key] for key in self.keys)

    def to_box(self, action: tuple | dict) -> np.ndarray:
        """
        The inverse of :meth:`to_space`: the box action of an action of the space.

        :param action: a tuple or dict with one entry per entry of the space
        :return: shape ``(K_int + K_cont,)``, ``float32``
        """
        flat = np.zeros(self.n_integer + self.n_continuous, np.float32)
        for key in self.integer_keys:
            part = self.slices[key]
            flat[part] = np.atleast_1d(action[key]) - self.start[part]
        for key in self.continuous_keys:
            flat[self.slices[key]] = np.asarray(action[key], np.float32)
        return flat


class MixedToBox(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """
    Expose a ``Tuple``/``Dict`` env of integer and continuous entries through one box for SAC.

    The box (:class:`~sb3_intsac.mixed.MixedBox`) holds the integer entries first, as integers ``0..n_k - 1``
    (``start`` offsets removed), then the continuous entries in their own bounds. Incoming actions are mapped
    back to the space's tuple or dict: the integers exactly (off the grid raises ``ValueError``), the continuous
    values as they are (clipped to the bounds only by float32 rounding; farther outside raises ``ValueError``).
    Without any ``Box`` entry the box is an :class:`IntegerBox`.

    :param env: env with a ``Tuple`` or flat ``Dict`` action space of ``Discrete``, ``MultiDiscrete`` and ``Box``
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        self.layout = MixedLayout(env.action_space)
        self.action_space = self.layout.box()

    def action(self, action: np.ndarray) -> tuple | dict:
        return self.layout.to_space(action)


class VecMixedToBox(VecEnvWrapper):
    """
    :class:`MixedToBox` for a ``VecEnv``: each env receives its own tuple or dict.

    :param venv: the vectorized env with a ``Tuple`` or flat ``Dict`` action space
    """

    def __init__(self, venv: VecEnv):
        self.layout = MixedLayout(venv.action_space)
        super().__init__(venv, action_space=self.layout.box())

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions).reshape(self.num_envs, -1)
        self.venv.step_async([self.layout.to_space(action) for action in actions])  # type: ignore[arg-type]

    def step_wait(self) -> VecEnvStepReturn:
        return self.venv.step_wait()

    def reset(self):  # type: ignore[no-untyped-def]
        return self.venv.reset()

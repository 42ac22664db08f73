"""Wrappers between integer action spaces and the integer box that SAC sees.

- :class:`MultiDiscreteToBox`: a ``MultiDiscrete`` or ``Discrete`` env seen through an :class:`IntegerBox`.
- :class:`VecMultiDiscreteToBox`: the same for a ``VecEnv``.
- :class:`Discretize`: a ``Box`` env seen as ``MultiDiscrete`` on the endpoint grid ``low + a * (high - low) / (N - 1)``.

``MultiDiscreteToBox(Discretize(env, 17))`` is the reference experiments' d17 setting; ``Discretize(env, 17)`` alone
is the same grid for algorithms that take ``MultiDiscrete`` actions (PPO).
"""

from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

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

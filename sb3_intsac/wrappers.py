"""Wrappers between integer action spaces and the integer box that SAC sees.

- :class:`MultiDiscreteToBox`: a ``MultiDiscrete``, ``Discrete`` or ``MultiBinary`` env seen through an :class:`IntegerBox`.
- :class:`VecMultiDiscreteToBox`: the same for a ``VecEnv``.
- :class:`Discretize`: a ``Box`` env seen as ``MultiDiscrete`` on the endpoint grid ``low + a * (high - low) / (N - 1)``.
- :class:`MixedToBox` / :class:`VecMixedToBox`: a ``Tuple``/``Dict`` env of integer and continuous entries seen
  through one :class:`~sb3_intsac.spaces.MixedBox` (integers first, then continuous values).

- :class:`FiniteHorizon`: an episode of fixed length as a finite-horizon problem (the time in the observation, the
  end a terminal state), for tasks whose episodes are the unit of the objective, such as PowerGym's days.

``MultiDiscreteToBox(Discretize(env, 17))`` is the reference experiments' d17 setting; ``Discretize(env, 17)`` alone
is the same grid for algorithms that take ``MultiDiscrete`` actions (PPO).
"""

import warnings
from collections.abc import Sequence

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.wrappers import TimeAwareObservation
from stable_baselines3.common.vec_env import VecEnv, VecEnvWrapper
from stable_baselines3.common.vec_env.base_vec_env import VecEnvStepReturn

from sb3_intsac.masks import has_action_masks, is_masked_space
from sb3_intsac.spaces import (
    IntegerSpace,
    MixedLayout,
    as_integers,
    check_finite_box,
    check_nvec,
    integer_box,
    integer_space_nvec,
)


def box_to_integer_action(action: np.ndarray, space: IntegerSpace) -> np.ndarray | int:
    """
    Map actions of the :class:`IntegerBox` (integers ``0..n_k-1`` as floats) to the exact actions of ``space``.

    :param action: shape ``(K,)`` or ``(batch, K)``
    :param space: the original ``Discrete``, ``MultiDiscrete`` or ``MultiBinary`` space
    :return: an ``int`` (one ``Discrete`` action), an array ``(batch,)`` of them, or arrays of the space's dtype
    :raises ValueError: an action off the integer grid or out of range
    """
    nvec, start = integer_space_nvec(space)
    a_int = as_integers(action, nvec) + start
    if isinstance(space, spaces.Discrete):
        return int(a_int[0]) if a_int.ndim == 1 else a_int[..., 0]
    return a_int.astype(space.dtype)


class MultiDiscreteToBox(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """
    Expose a ``MultiDiscrete``, ``Discrete`` or ``MultiBinary`` env through an :class:`IntegerBox` over ``[0, n_k - 1]``
    (a ``Discrete`` env's one dimension marked categorical, :func:`~sb3_intsac.spaces.integer_box`).

    Incoming actions are mapped back to the exact integers the env expects (``start`` offsets included);
    anything off the grid or out of range raises ``ValueError`` instead of being rounded.

    :param env: env with a ``Discrete`` or flat ``MultiDiscrete`` action space
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        self.action_space = integer_box(env.action_space)
        if has_action_masks(env) and not is_masked_space(env.observation_space):
            warnings.warn(
                "MultiDiscreteToBox: the env has action_masks(), which an algorithm given this wrapper never sees "
                "(it would pick infeasible integers): give the env itself to IntegerSAC (or IntegerTQC, "
                "IntegerCrossQ), which wraps it and uses the masks, or wrap it with "
                "sb3_intsac.masks.ActionMaskObservation first (IntegerMultiInputPolicy then reads them; see "
                "docs/masks.md)",
                stacklevel=2,
            )

    def action(self, action: np.ndarray) -> np.ndarray | int:
        """
        One action of the :class:`IntegerBox` (floats, shape ``(K,)``) as the env's own action; an action of an
        integer dtype is taken to be the env's own already (what :meth:`sb3_intsac.IntegerSAC.predict` returns,
        so that ``evaluate_policy(model, model.get_env())`` works), checked against the env's space, as
        :class:`VecMultiDiscreteToBox` does.
        """
        if np.issubdtype(np.asarray(action).dtype, np.integer):  # the env's own action (IntegerSAC.predict)
            space = self.env.action_space
            own = np.asarray(action).reshape(space.shape or ())
            if not space.contains(own.astype(space.dtype) if own.ndim else own.item()):
                raise ValueError(f"integer action {own.tolist()} is not an action of the env's space {space}")
            return int(own) if isinstance(space, spaces.Discrete) else own.astype(space.dtype)
        if np.shape(action) != self.action_space.shape:  # a batch belongs to VecMultiDiscreteToBox
            raise ValueError(
                f"action has shape {np.shape(action)}, expected {self.action_space.shape} (one action "
                "of this env; for a batch of envs wrap the VecEnv with VecMultiDiscreteToBox)"
            )
        return box_to_integer_action(action, self.env.action_space)  # type: ignore[arg-type]  # checked in __init__


class VecMultiDiscreteToBox(VecEnvWrapper):
    """
    :class:`MultiDiscreteToBox` for a ``VecEnv`` whose action space is ``Discrete`` or ``MultiDiscrete``.

    Actions of the :class:`IntegerBox` (floats, what SAC's policy gives) are mapped to the env's own actions.
    Actions of an integer dtype are taken to be the env's own actions already (what
    :meth:`sb3_intsac.IntegerSAC.predict` returns, so that an evaluation env wrapped the way the training env is
    takes them) and are passed on after a check against the env's space.

    :param venv: the vectorized env
    """

    def __init__(self, venv: VecEnv):
        super().__init__(venv, action_space=integer_box(venv.action_space))

    def step_async(self, actions: np.ndarray) -> None:
        actions = np.asarray(actions)
        if np.issubdtype(actions.dtype, np.integer):  # the env's own actions (IntegerSAC.predict)
            space = self.venv.action_space
            own = actions.reshape(self.num_envs, *(space.shape or ()))
            if not all(space.contains(action) for action in own):
                raise ValueError(f"integer actions {actions.tolist()} are not actions of the env's space {space}")
            self.venv.step_async(own)
            return
        own_actions = box_to_integer_action(actions.reshape(self.num_envs, -1), self.venv.action_space)  # type: ignore[arg-type]
        self.venv.step_async(np.asarray(own_actions))

    def step_wait(self) -> VecEnvStepReturn:
        return self.venv.step_wait()

    def reset(self):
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
        nvec = check_nvec(np.broadcast_to(n_bins, box.shape) if np.ndim(n_bins) == 0 else n_bins)  # type: ignore[arg-type]
        if nvec.shape != box.shape:
            raise ValueError(f"n_bins has {len(nvec)} entries but the action space has {box.shape[0]} dimensions")
        self.n_bins = nvec
        self.action_space = spaces.MultiDiscrete(nvec)

    def action(self, action: np.ndarray) -> np.ndarray:
        a_int = np.asarray(action)
        if not self.action_space.contains(a_int.astype(self.action_space.dtype)) or np.any(a_int != np.round(a_int)):
            raise ValueError(f"action {a_int.tolist()} is not in {self.action_space}")
        box = self.env.action_space
        assert isinstance(box, spaces.Box)  # checked in __init__
        low, high = box.low.astype(np.float64), box.high.astype(np.float64)
        value = low + (high - low) * (a_int / (self.n_bins - 1))
        return np.clip(value, low, high).astype(box.dtype)


class FiniteHorizon(TimeAwareObservation):
    """
    An episode of fixed length ``T`` as a finite-horizon problem: the observation ends with the time ``t / T``
    (gymnasium's ``TimeAwareObservation``, normalized and flattened) and the end of the episode at ``t = T``
    is a terminal state (``terminated=True, truncated=False``) instead of a time limit.

    With the env's time limit (PowerGym's day: ``truncated`` at ``t = 24``) SB3 bootstraps across the end:
    the target of the last step is ``r + gamma * Q(s_T, .)``, so a value learned by bootstrapping carries the
    return of every later episode, which no action of this one changes. When each episode is the unit of the
    objective (a PowerGym day is scored alone and the next starts from its own reset), the terminal end makes
    ``Q`` the return of the rest of the episode, and the time makes that a function of the observation. The
    rewards are unchanged. A truncation before ``t = T`` (another time limit) stays a truncation.

    :param env: an env whose spec gives ``max_episode_steps`` (or wrapped in a ``TimeLimit``), a ``Box`` or
        ``Dict`` observation space
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)  # first: FiniteHorizon(env) rebuilds it, not the parent's args
        super().__init__(env, flatten=True, normalize_time=True)

    def step(self, action):
        obs, reward, terminated, truncated, info = super().step(action)
        if truncated and self.timesteps >= self.max_timesteps:
            terminated, truncated = True, False
        return obs, reward, terminated, truncated, info


# ---------------------------------------------------------------------------------------------------------------
# Mixed integer and continuous actions: Tuple / Dict -> one box


class MixedToBox(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """
    Expose a ``Tuple``/``Dict`` env of integer and continuous entries through one box for SAC.

    The box (:class:`~sb3_intsac.spaces.MixedBox`) holds the integer entries first, as integers ``0..n_k - 1``
    (``start`` offsets removed), then the continuous entries in their own bounds. Incoming actions are mapped
    back to the space's tuple or dict: the integers exactly (off the grid raises ``ValueError``), the continuous
    values as they are (clipped to the bounds only by float32 rounding; farther outside raises ``ValueError``).
    Without any ``Box`` entry the box is an :class:`IntegerBox`.

    :param env: env with a ``Tuple`` or flat ``Dict`` action space of ``Discrete``, ``MultiDiscrete`` and ``Box``
    """

    def __init__(self, env: gym.Env):
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        self.layout = MixedLayout(env.action_space)  # type: ignore[arg-type]  # it checks the space
        self.action_space = self.layout.box()

    def action(self, action: np.ndarray) -> tuple | dict:
        return self.layout.to_space(action)


class VecMixedToBox(VecEnvWrapper):
    """
    :class:`MixedToBox` for a ``VecEnv``: each env receives its own tuple or dict.

    A list of tuples or dicts (what :meth:`sb3_intsac.IntegerSAC.predict` returns) is taken to be the env's own
    actions already and passed on after a check against the env's space.

    :param venv: the vectorized env with a ``Tuple`` or flat ``Dict`` action space
    """

    def __init__(self, venv: VecEnv):
        self.layout = MixedLayout(venv.action_space)  # type: ignore[arg-type]  # it checks the space
        super().__init__(venv, action_space=self.layout.box())

    def step_async(self, actions: np.ndarray) -> None:
        if isinstance(actions, (list, tuple)) and actions and isinstance(actions[0], (tuple, dict)):
            if len(actions) != self.num_envs or not all(self.venv.action_space.contains(a) for a in actions):
                raise ValueError(f"{actions} are not {self.num_envs} actions of the env's space {self.venv.action_space}")
            self.venv.step_async(list(actions))
            return
        actions = np.asarray(actions).reshape(self.num_envs, -1)
        self.venv.step_async([self.layout.to_space(action) for action in actions])  # type: ignore[arg-type]

    def step_wait(self) -> VecEnvStepReturn:
        return self.venv.step_wait()

    def reset(self):
        return self.venv.reset()

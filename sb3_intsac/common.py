"""The integer extras of the SAC family, in one piece that IntegerSAC, IntegerTQC and IntegerCrossQ combine with
their parent (SB3's SAC, sb3-contrib's TQC and CrossQ): aliases, env wrapping, on-grid warm-up, entropy target,
guards, and ``predict`` in the env's own action space."""

import inspect
import warnings
from collections.abc import Sequence
from typing import TYPE_CHECKING, Any, ClassVar, TypeVar

import numpy as np
import torch as th
from gymnasium import spaces
from stable_baselines3.common.base_class import BaseAlgorithm, maybe_make_env
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.noise import ActionNoise
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.policies import BasePolicy
from stable_baselines3.common.type_aliases import GymEnv, MaybeCallback
from stable_baselines3.common.vec_env import DummyVecEnv, VecEnv

from sb3_intsac.buffers import DictNStepReplayBuffer
from sb3_intsac.masks import (
    MASK_KEY,
    ActionMaskObservation,
    check_batch_sizes,
    check_mask,
    has_action_masks,
    is_masked_space,
    masked_observation,
    needs_mask_observation,
)
from sb3_intsac.policies import IntegerPolicyMixin
from sb3_intsac.spaces import (
    IntegerSpace,
    MixedBox,
    MixedLayout,
    MixedSpace,
    check_finite,
    check_finite_box,
    grid_index,
    grid_value,
    mask_blocks,
    resolve_categorical,
)
from sb3_intsac.wrappers import (
    MixedToBox,
    MultiDiscreteToBox,
    VecMixedToBox,
    VecMultiDiscreteToBox,
    box_to_integer_action,
)

SelfIntegerAlgorithm = TypeVar("SelfIntegerAlgorithm", bound="IntegerActionsMixin")

# Fraction of the maximum entropy sum_k log(n_k) used as SAC's target entropy with ent_coef="auto".
# Chosen by the sweep in docs/method.md (benchmarks/probes/entropy_sweep.py).
DEFAULT_TARGET_ENTROPY_FRACTION = 0.1
# Initial value of the temperature with ent_coef="auto" (SB3's is 1.0): a categorical policy whose rewards are of
# order 1 stays near uniform for thousands of steps from 1.0. Chosen by benchmarks/probes/identity.py (docs/method.md,
# "the temperature's start"); "auto_1.0" gives SB3's start.
DEFAULT_INITIAL_ENT_COEF = 0.1


def warn_if_no_gradient_step(model: Any, total_timesteps: int, reset_num_timesteps: bool = True) -> bool:
    """
    Warn when an off-policy model's ``learn(total_timesteps)`` would end before ``learning_starts``: it would only
    collect warm-up transitions and leave the policy untrained, which is easy to miss.

    :return: whether it warned
    """
    learning_starts = getattr(model, "learning_starts", None)
    if learning_starts is None:
        return False
    end = total_timesteps + (0 if reset_num_timesteps else model.num_timesteps)
    if end > learning_starts:
        return False
    warnings.warn(
        f"training ends at step {end}, not past learning_starts={learning_starts}: no gradient step "
        "will be taken and the policy stays untrained; give more steps or a smaller learning_starts",
        UserWarning,
        stacklevel=3,
    )
    return True


def own_action_space(space: spaces.Space | None) -> spaces.Space | None:
    """The action space an integer algorithm's ``predict`` answers in: the env's, when it is integer or mixed, else None."""
    return space if isinstance(space, IntegerSpace | MixedSpace) else None


if TYPE_CHECKING:  # for the type checker, the mixin is the off-policy algorithm it is combined with
    _ParentAlgorithm = OffPolicyAlgorithm
else:
    _ParentAlgorithm = object


class IntegerActionsMixin(_ParentAlgorithm):
    """
    The integer extras of an algorithm of the SAC family; combine it with the parent, first:
    ``class IntegerSAC(IntegerActionsMixin, SAC)``. Everything is the parent's except:

    - the policy aliases (the subclass's :attr:`policy_aliases`, and :attr:`mixed_policy_aliases` for a mixed
      integer and continuous action space) mean the integer policies; a policy class must subclass
      :attr:`integer_policy`;
    - ``Discrete`` and ``MultiDiscrete`` envs are wrapped with :class:`~sb3_intsac.wrappers.MultiDiscreteToBox`
      for you, and :meth:`predict` returns actions of the env's own space; a ``Box`` env needs
      ``policy_kwargs=dict(n_bins=N)`` (N points per dimension on its endpoint grid);
    - ``Tuple`` and ``Dict`` envs of integer and continuous entries are wrapped with
      :class:`~sb3_intsac.wrappers.MixedToBox` and get the mixed policy (:mod:`sb3_intsac.mixed`);
      :meth:`predict` returns their tuples or dicts (a list of them for a batch);
    - warm-up actions (before ``learning_starts``) are uniform on the integer grid, and the replay buffer only
      ever holds grid values;
    - ``ent_coef="auto"`` (the default) starts the temperature at :data:`DEFAULT_INITIAL_ENT_COEF`, not SB3's 1.0
      (``"auto_1.0"`` gives SB3's start);
    - ``categorical`` chooses, per integer dimension, what the critic sees of it (:mod:`sb3_intsac.critics`): the
      grid value (ordinal, the paper's) or its one-hot (categorical, for unordered choices); ``Discrete`` envs
      default to categorical, ``MultiDiscrete``, ``MultiBinary`` and ``Box`` with ``n_bins`` to ordinal;
    - ``target_entropy="auto"`` means ``target_entropy_fraction * sum_k log(n_k)`` (the categorical policy's
      entropy is positive, so SB3's ``-K`` would only drive the temperature to 0), minus 1 per continuous
      dimension of a mixed action (SB3's own target for its squashed Gaussian);
    - ``action_noise`` and gSDE are rejected: exploration comes from the categorical policy;
    - an env with invalid-action masks (``action_masks()``, sb3-contrib's convention) is wrapped with
      :class:`~sb3_intsac.masks.ActionMaskObservation` and the alias ``"MlpPolicy"`` means the
      ``"MultiInputPolicy"``: masked integers are never sampled (warm-up included), stored, or predicted, and
      ``predict`` takes ``action_masks=``; the auto entropy target is then the fraction of the mean, over the
      states collected so far, of ``sum_k log(feasible integers of dimension k)``;
    - a NaN the env returns is named where it came from, and ``learn`` warns when it would take no gradient step.

    :param policy: the policy model to use (an alias or a subclass of :attr:`integer_policy`)
    :param env: the environment to learn from (if registered in Gym, can be str)
    :param target_entropy_fraction: target entropy of ``ent_coef="auto"`` as a fraction of the maximum entropy
    :param categorical: the integer dimensions the critic sees as one-hots: True (all), False (none), their indices,
        or None (the action space's default); the same as ``policy_kwargs=dict(categorical=...)``
    :param kwargs: every other parameter of the parent algorithm
    """

    integer_policy: ClassVar[type[IntegerPolicyMixin]]  # the policies this algorithm takes (and subclasses)
    policy_aliases: ClassVar[dict[str, type[BasePolicy]]]  # what the aliases mean
    mixed_policy_aliases: ClassVar[dict[str, type[BasePolicy]]]  # what the aliases mean for a mixed action space
    # the replay buffer of Dict observations (masks among them) where the parent's train() needs its own (CrossQ)
    dict_replay_buffer_class: ClassVar[type[ReplayBuffer] | None] = None
    # what the parent algorithm provides, as the mixin uses it
    policy: Any
    actor: Any
    action_space: spaces.Space
    observation_space: spaces.Space
    replay_buffer_class: type[ReplayBuffer] | None
    replay_buffer_kwargs: dict[str, Any]
    gamma: float
    num_timesteps: int
    _last_obs: Any
    target_entropy: Any
    __signature__: ClassVar[inspect.Signature]  # set for each algorithm by __init_subclass__

    def __init_subclass__(cls, **kwargs: Any) -> None:
        """
        The algorithm's signature, as ``help()``, ``inspect.signature`` and the launcher's entry check read it: the
        integer parameters, then every parameter of the continuous parent (keyword-only: they reach it through
        ``**kwargs``), with the parent's defaults and annotations.
        """
        super().__init_subclass__(**kwargs)
        parent = next(
            (
                klass
                for klass in cls.__mro__[1:]
                if issubclass(klass, BaseAlgorithm) and not issubclass(klass, IntegerActionsMixin)
            ),
            None,
        )
        if parent is None:  # a mixin of mixins: no algorithm to take the parameters from
            return
        own = [p for p in inspect.signature(IntegerActionsMixin.__init__).parameters.values() if p.kind != p.VAR_KEYWORD]
        names = {p.name for p in own}
        inherited = [
            p.replace(kind=inspect.Parameter.KEYWORD_ONLY)
            for p in inspect.signature(parent.__init__).parameters.values()
            if p.name not in names and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
        ]
        cls.__signature__ = inspect.Signature([*own[1:], *inherited])  # without self

    def __init__(
        self,
        policy: str | type[BasePolicy],
        env: GymEnv | str | None,
        target_entropy_fraction: float = DEFAULT_TARGET_ENTROPY_FRACTION,
        categorical: bool | Sequence[int] | None = None,
        **kwargs: Any,
    ):
        name = type(self).__name__
        if categorical is not None:
            policy_kwargs = dict(kwargs.get("policy_kwargs") or {})
            if policy_kwargs.get("categorical", categorical) != categorical:
                raise ValueError(
                    f"{name}: categorical={categorical!r} and policy_kwargs categorical="
                    f"{policy_kwargs['categorical']!r} differ; give it once"
                )
            kwargs["policy_kwargs"] = {**policy_kwargs, "categorical": categorical}
        if kwargs.get("ent_coef", "auto") == "auto":
            kwargs["ent_coef"] = f"auto_{DEFAULT_INITIAL_ENT_COEF}"
        if kwargs.get("action_noise") is not None:
            raise ValueError(f"{name} does not take action_noise: integer actions cannot be perturbed by noise")
        if kwargs.get("use_sde"):
            raise ValueError(f"{name} does not support gSDE (use_sde=True): it is a Gaussian exploration scheme")
        if not 0 < target_entropy_fraction <= 1:
            raise ValueError(f"target_entropy_fraction must be in (0, 1], got {target_entropy_fraction}")
        if isinstance(policy, type) and not issubclass(policy, self.integer_policy):
            raise TypeError(f"{name} needs an {self.integer_policy.__name__} (or a subclass), got {policy.__name__}")
        env = maybe_make_env(env, kwargs.get("verbose", 0)) if env is not None else None
        self.target_entropy_fraction = target_entropy_fraction
        masked = env is not None and (has_action_masks(env) or is_masked_space(env.observation_space))
        if masked and policy == "MlpPolicy":  # the mask rides in a Dict observation
            if "MultiInputPolicy" not in self.policy_aliases:
                raise TypeError(
                    f"{name} has no MultiInputPolicy, which invalid-action masks need (the mask is part of a Dict observation)"
                )
            policy = "MultiInputPolicy"
        self._feasible_entropy = [0.0, 0]  # sum over collected states of sum_k log(feasible_k), and their count
        space = getattr(env, "action_space", None)
        # The user's own action space when it is Discrete/MultiDiscrete/Tuple/Dict: predict() answers in it.
        self.env_action_space = own_action_space(space)
        if (
            isinstance(policy, str)
            and policy in self.mixed_policy_aliases
            and (isinstance(space, MixedBox) or (isinstance(space, MixedSpace) and MixedLayout(space).n_continuous))
        ):
            policy = self.mixed_policy_aliases[policy]
        # the parent's own parameters are in kwargs; SB3's load gives env=None
        super().__init__(policy, env, **kwargs)  # type: ignore[arg-type]

    @classmethod
    def wrap_eval_env(cls, env: GymEnv) -> VecEnv:
        """
        An evaluation env wrapped the way the algorithm wraps its training env.

        SB3's ``EvalCallback`` copies ``VecNormalize`` statistics from the training env to the evaluation env
        wrapper by wrapper, and warns when their types differ: give it an evaluation env wrapped by this. It takes
        :meth:`predict`'s actions (in the env's own space) as they are.

        :param env: the evaluation env (a gym env or a ``VecEnv``), with the training env's action space
        :return: the wrapped ``VecEnv``
        """
        if not isinstance(env, VecEnv):  # vectorized first, so that the integer wrapper is the VecEnv one
            if needs_mask_observation(env):
                env = ActionMaskObservation(env)
            gym_env = env
            env = DummyVecEnv([lambda: gym_env])
        return cls._wrap_env(env, monitor_wrapper=False)

    @staticmethod
    def _wrap_env(env: GymEnv, verbose: int = 0, monitor_wrapper: bool = True) -> VecEnv:
        if needs_mask_observation(env):
            if isinstance(env, VecEnv):
                raise TypeError(
                    "a VecEnv whose envs have action_masks(): wrap each env with sb3_intsac.masks.ActionMaskObservation "
                    "before vectorizing (e.g. make_vec_env(..., wrapper_class=ActionMaskObservation)), so that the "
                    "final observation of an episode carries its own mask"
                )
            env = ActionMaskObservation(env)
        space = env.action_space
        if isinstance(space, IntegerSpace):
            env = VecMultiDiscreteToBox(env) if isinstance(env, VecEnv) else MultiDiscreteToBox(env)
        elif isinstance(space, MixedSpace):
            env = VecMixedToBox(env) if isinstance(env, VecEnv) else MixedToBox(env)
        elif isinstance(space, spaces.Box):
            check_finite_box(space)
        else:
            raise TypeError(
                f"integer actions support Box (with n_bins), MultiDiscrete, Discrete and Tuple/Dict (of those) action "
                f"spaces; {type(space).__name__} action spaces ({space}) are not supported yet"
            )
        return BaseAlgorithm._wrap_env(env, verbose, monitor_wrapper)

    def set_env(self, env: GymEnv, force_reset: bool = True) -> None:
        """
        SB3's ``set_env``; :meth:`predict` then answers in the new env's own action space (its ``start`` offsets).

        :raise ValueError: the new env's integers are not the model's (SB3's check of the spaces)
        """
        space = own_action_space(env.action_space)
        super().set_env(env, force_reset)  # SB3 refuses another grid (the IntegerBoxes differ)
        if space is not None:
            self.env_action_space = space

    @classmethod
    def load(cls, path: Any, env: GymEnv | None = None, *args: Any, **kwargs: Any) -> Any:
        """
        SB3's ``load``; with ``env``, :meth:`predict` answers in that env's own action space, not the saved one.

        :raise ValueError: the env's integers are not the model's (SB3's check of the spaces)
        """
        categorical = kwargs.pop("categorical", None)
        model = super().load(path, env, *args, **kwargs)  # SB3 refuses another grid (the IntegerBoxes differ)
        if categorical is not None:  # SB3 would only set an attribute: the critic's input is the saved one
            actor = model.policy.actor
            wanted = resolve_categorical(categorical, len(model.policy.nvec), int(actor.n_continuous))
            if wanted != model.policy.categorical:
                raise ValueError(
                    f"categorical={categorical!r} (dimensions {list(wanted)}): the model {path} was "
                    f"trained with categorical dimensions {list(model.policy.categorical)}; its critic "
                    "takes that input, so load it without categorical= (or with that choice)"
                )
        space = None if env is None else own_action_space(env.action_space)
        if space is not None:
            model.env_action_space = space
        return model

    def set_parameters(self, load_path_or_dict: Any, exact_match: bool = True, device: Any = "auto") -> None:
        """
        SB3's ``set_parameters``; parameters of another grid, network or algorithm are a ``ValueError`` that says
        so, not PyTorch's list of tensor sizes.
        """
        try:
            super().set_parameters(load_path_or_dict, exact_match, device)
        except RuntimeError as error:
            if "Error(s) in loading state_dict" not in str(error):
                raise
            detail = str(error).strip().splitlines()
            raise ValueError(
                f"these parameters do not fit this {type(self).__name__} (integer grid nvec="
                f"{self.policy.nvec.tolist()}, categorical dimensions {list(self.policy.categorical)}, "
                f"{type(self.policy).__name__}): they come from a model of another algorithm, grid or network "
                f"({detail[1].strip() if len(detail) > 1 else detail[0]})"
            ) from error

    def _setup_model(self) -> None:
        auto_target = self.target_entropy == "auto"
        # whether the target is the automatic one (a loaded model's target is already a number: keep its flag)
        self._auto_target = auto_target or getattr(self, "_auto_target", False)
        n_steps = int(getattr(self, "n_steps", 1))
        if self.replay_buffer_class is None and isinstance(self.observation_space, spaces.Dict):
            if n_steps > 1:  # SB3 sets up n-step returns for flat observations only (masks make them Dict)
                if self.dict_replay_buffer_class is not None:
                    raise ValueError(
                        f"{type(self).__name__}: n-step returns (n_steps={n_steps}) with Dict "
                        "observations (an env with action masks) are not supported; use n_steps=1"
                    )
                self.replay_buffer_class = DictNStepReplayBuffer
                self.replay_buffer_kwargs.update({"n_steps": n_steps, "gamma": self.gamma})
            elif self.dict_replay_buffer_class is not None:
                self.replay_buffer_class = self.dict_replay_buffer_class  # instead of SB3's DictReplayBuffer
        with warnings.catch_warnings():
            # SB3 warns that n_steps is ignored whenever a buffer class is set, so also for the project's Dict buffer
            # and on every load (the saved class is SB3's NStepReplayBuffer): true only if the kwargs lack n_steps
            if n_steps > 1 and self.replay_buffer_kwargs.get("n_steps") == n_steps:
                warnings.filterwarnings("ignore", message=r"`n_steps=\d+` is ignored because a custom")
            super()._setup_model()
        if auto_target:  # the integer part's positive target, and SB3's -1 per continuous dimension of a mixed action
            n_continuous = int(self.policy.actor.n_continuous)
            max_entropy = float(self.policy.actor.action_dist.max_entropy)
            self.target_entropy = self.target_entropy_fraction * max_entropy - n_continuous

    def _sample_action(
        self,
        learning_starts: int,
        action_noise: ActionNoise | None = None,
        n_envs: int = 1,
    ) -> tuple[np.ndarray, np.ndarray]:
        """
        Integers uniform on the grid during warm-up, then the actor's STGS sample.

        A mixed action's continuous part is uniform in [-1, 1] during warm-up (SB3's warm-up, scaled), then the
        actor's squashed Gaussian sample.

        :return: the action for the env (its units) and the grid action for the replay buffer
        """
        nvec = self.policy.nvec
        n_continuous = int(self.policy.actor.n_continuous)
        mask = self._last_obs.get(MASK_KEY) if isinstance(self._last_obs, dict) else None
        if mask is not None:
            self._track_feasible_entropy(mask.astype(bool), nvec)
        if self.num_timesteps < learning_starts:
            random = self.action_space.np_random
            if mask is None:
                a_int = random.integers(0, nvec, size=(n_envs, len(nvec)))
            else:  # uniform among the feasible integers of each dimension: the largest random score wins
                scores = np.where(mask.astype(bool), random.random(mask.shape), -1.0)
                a_int = np.stack([block.argmax(axis=1) for block in mask_blocks(scores, nvec)], 1)
            continuous = random.uniform(-1, 1, size=(n_envs, n_continuous)).astype(np.float32) if n_continuous else None
        else:
            assert self._last_obs is not None, "self._last_obs was not set"
            with th.no_grad():
                observation, _ = self.policy.obs_to_tensor(self._last_obs)
                actor_action = self.actor(observation).cpu().numpy()
            a_int = grid_index(actor_action[:, : len(nvec)], nvec)
            continuous = actor_action[:, len(nvec) :]
        buffer_action = grid_value(a_int.astype(np.float32), nvec.astype(np.float32))
        if n_continuous:
            buffer_action = np.concatenate([buffer_action, continuous], axis=1)
        return self.policy.unscale_action(buffer_action), buffer_action

    def _track_feasible_entropy(self, mask: np.ndarray, nvec: np.ndarray) -> None:
        """With masks and ``target_entropy="auto"``: the target follows the feasible sets of the collected states."""
        if not self._auto_target:
            return
        feasible = np.stack([block.sum(axis=1) for block in mask_blocks(mask, nvec)], 1)
        self._feasible_entropy[0] += float(np.log(feasible).sum())
        self._feasible_entropy[1] += len(mask)
        mean = self._feasible_entropy[0] / self._feasible_entropy[1]
        self.target_entropy = self.target_entropy_fraction * mean - int(self.policy.actor.n_continuous)

    def _store_transition(
        self,
        replay_buffer: Any,
        buffer_action: np.ndarray,
        new_obs: Any,
        reward: np.ndarray,
        dones: np.ndarray,
        infos: list[dict[str, Any]],
    ) -> None:
        """SB3's, after checking what the env returned: a NaN is named where it came from, not at the actor."""
        step = f"at step {self.num_timesteps}"
        check_finite(reward, f"reward the env returned {step}")
        check_finite(new_obs, f"observation the env returned {step}")
        for info in infos:
            if "terminal_observation" in info:
                check_finite(info["terminal_observation"], f"final observation of the episode ending {step}")
        super()._store_transition(replay_buffer, buffer_action, new_obs, reward, dones, infos)

    def learn(
        self: SelfIntegerAlgorithm,
        total_timesteps: int,
        callback: MaybeCallback = None,
        log_interval: int = 4,
        tb_log_name: str = "",
        reset_num_timesteps: bool = True,
        progress_bar: bool = False,
    ) -> SelfIntegerAlgorithm:
        """The parent's ``learn`` (``tb_log_name`` defaults to the class name), warning when it takes no gradient step."""
        warn_if_no_gradient_step(self, total_timesteps, reset_num_timesteps)
        return super().learn(
            total_timesteps, callback, log_interval, tb_log_name or type(self).__name__, reset_num_timesteps, progress_bar
        )

    def predict(
        self,
        observation: np.ndarray | dict[str, np.ndarray],
        state: tuple[np.ndarray, ...] | None = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = False,
        action_masks: np.ndarray | None = None,
    ) -> tuple[np.ndarray, tuple[np.ndarray, ...] | None]:
        """
        Like the parent's ``predict``, with actions in the env's own space: integers for a ``Discrete``/``MultiDiscrete``
        env; for a ``Tuple``/``Dict`` env, one tuple or dict (a list of them, one per env, for a batch of
        observations, which is what a ``DummyVecEnv`` of such envs takes).

        :param action_masks: for a model trained with masks, the feasible integers (``env.action_masks()``, one
            or a batch), unless the observation is already a masked one (from the model's own env)
        :raise ValueError: a masked model without a mask, a mask of the wrong length or with a dimension whose
            integers are all masked
        """
        masked = is_masked_space(self.observation_space)
        if action_masks is not None:
            if not masked:
                raise ValueError("action_masks given to a model trained without masks")
            mask = check_mask(action_masks, self.policy.nvec, "given to predict")
            check_batch_sizes(observation, mask, self.observation_space)  # type: ignore[arg-type]  # masked: a Dict
            observation = masked_observation(observation, mask)
        elif masked:
            if not (isinstance(observation, dict) and MASK_KEY in observation):
                raise ValueError(
                    "this model was trained with invalid-action masks: pass action_masks= (the env's "
                    "action_masks()) or the masked observation of its env"
                )
            check_mask(observation[MASK_KEY], self.policy.nvec, "in the observation given to predict")
        actions, state = super().predict(observation, state, episode_start, deterministic)
        if isinstance(self.env_action_space, MixedSpace):
            layout = MixedLayout(self.env_action_space)
            if actions.ndim == 1:
                return layout.to_space(actions), state  # type: ignore[return-value]
            return [layout.to_space(action) for action in actions], state  # type: ignore[return-value]
        if self.env_action_space is not None:
            actions = np.asarray(box_to_integer_action(actions, self.env_action_space))  # type: ignore[arg-type]
        return actions, state

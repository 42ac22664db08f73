"""
The RL Zoo glue behind ``python -m sb3_intsac.train`` and ``python -m sb3_intsac.enjoy``.

rl_zoo3 does the work (argument parsing, env creation, callbacks, saving, Optuna); this module only

* registers ``intsac``, ``inttqc`` and ``intcrossq`` (:class:`~sb3_intsac.IntegerSAC`,
  :class:`~sb3_intsac.IntegerTQC`, :class:`~sb3_intsac.IntegerCrossQ`) next to rl_zoo3's algorithms, with
  Optuna samplers and a converter,
* imports the env registrations (PyBullet, PowerGym) when they are installed,
* points the integer algorithms, ``sac`` and ``ppo`` at the YAML files shipped in ``sb3_intsac/hyperparams``,
* adds ``--n-bins`` (the grid of a Box action space, for the integer algorithms and the discretized ``ppo``
  baseline),
* checks ``--env`` and the YAML entry up front, so that a mistake names the env, the file and the key.
"""

import argparse
import contextlib
import difflib
import functools
import importlib
import inspect
import io
import os
import signal
import sys
import types
import zipfile
from collections.abc import Callable, Iterator
from typing import Any, cast

import gymnasium as gym
import numpy as np
import optuna
import yaml
from gymnasium import spaces
from rl_zoo3 import exp_manager as zoo_exp_manager
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.hyperparams_opt import HYPERPARAMS_CONVERTER, HYPERPARAMS_SAMPLER
from rl_zoo3.utils import ALGOS, get_wrapper_class
from stable_baselines3.common.callbacks import EvalCallback

from sb3_intsac.buffers import end_stored_episodes
from sb3_intsac.common import IntegerActionsMixin, warn_if_no_gradient_step
from sb3_intsac.family import ALGORITHMS, HYPERPARAMS_DIR, INTEGER_ALGORITHMS
from sb3_intsac.masks import is_masked_space, needs_mask_observation, unmasked_keys
from sb3_intsac.samplers import NORMALIZE_CHOICES, convert_intsac_params
from sb3_intsac.stopping import StopTrainingOnRequest, stop_on_signals

# Algorithms whose default YAML is shipped with this package (the others keep rl_zoo3's)
OWN_ALGOS = (*INTEGER_ALGORITHMS, "sac", "ppo")
# Algorithms for which ``--n-bins`` discretizes a Box action space
DISCRETIZING_ALGOS = (*INTEGER_ALGORITHMS, "ppo")
DEFAULT_N_BINS = 17
DISCRETIZE_WRAPPER = "sb3_intsac.wrappers.Discretize"
MASK_WRAPPER = "sb3_intsac.masks.ActionMaskObservation"

# Keys that rl_zoo3's ExperimentManager consumes itself, plus ours (``n_bins``)
ZOO_KEYS = {
    "n_timesteps",
    "n_envs",
    "normalize",
    "env_wrapper",
    "vec_env_wrapper",
    "frame_stack",
    "callback",
    "env_kwargs",
    "monitor_kwargs",
    "noise_type",
    "noise_std",
    "n_bins",
}
# Constructor arguments that the launcher passes itself, from the command line
COMMAND_LINE_KEYS = {
    "env": "--env",
    "seed": "--seed",
    "verbose": "--verbose",
    "device": "--device",
    "tensorboard_log": "--tensorboard-log",
}
SCHEDULE_KEYS = ("learning_rate", "clip_range", "clip_range_vf", "delta_std")


def schedules(hyperparams: dict[str, Any]) -> dict[str, str]:
    """The entry's schedules (``learning_rate: lin_7.3e-4`` ...): rl_zoo3 runs each over the run's whole budget."""
    return {key: value for key, value in hyperparams.items() if key in SCHEDULE_KEYS and isinstance(value, str)}


# Numeric hyperparameters of SB3's algorithms: (kind, lowest, highest, lowest included); kind "int" or "float"
NUMBER_KEYS: dict[str, tuple[str, float, float, bool]] = {
    "batch_size": ("int", 1, float("inf"), True),
    "buffer_size": ("int", 1, float("inf"), True),
    "learning_starts": ("int", 0, float("inf"), True),
    "n_steps": ("int", 1, float("inf"), True),
    "n_epochs": ("int", 1, float("inf"), True),
    "n_envs": ("int", 1, float("inf"), True),
    "gamma": ("float", 0, 1, False),
    "gae_lambda": ("float", 0, 1, True),
    "tau": ("float", 0, 1, False),
    "target_entropy_fraction": ("float", 0, 1, False),
    "max_grad_norm": ("float", 0, float("inf"), False),
    "vf_coef": ("float", 0, float("inf"), True),
}


class HyperparameterError(ValueError):
    """A YAML file (or a ``-params`` override) that the launcher cannot use."""


def import_env_packages() -> None:
    """
    Register the project's environments in gymnasium's registry.

    PyBullet envs come from ``pybullet_envs_gymnasium`` (extra ``bullet``), the PowerGym envs from
    ``sb3_intsac.envs.powergym`` (extra ``powergym``); either is skipped when it is not installed.
    """
    for module in ("pybullet_envs_gymnasium", "sb3_intsac.envs.powergym"):
        try:
            importlib.import_module(module)
        except ImportError:
            pass


def register_algorithm() -> None:
    """Add the integer algorithms to rl_zoo3's algorithms, samplers and converters (idempotent)."""
    for name, spec in ALGORITHMS.items():
        ALGOS[name] = spec.algorithm  # type: ignore[assignment]  # an IntegerActionsMixin with its parent
        HYPERPARAMS_SAMPLER[name] = spec.sampler
        HYPERPARAMS_CONVERTER[name] = convert_intsac_params


# ---------------------------------------------------------------------------------------------------------------
# Checking a YAML entry


def _constructor_parameters(algo_class: type) -> set[str]:
    """Names accepted by ``algo_class``'s constructor, as ``inspect.signature`` gives them (an integer algorithm's
    signature lists its parent's parameters too, :meth:`~sb3_intsac.common.IntegerActionsMixin.__init_subclass__`)."""
    parameters = inspect.signature(algo_class).parameters.values()
    return {p.name for p in parameters if p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)}


def evaluate_policy_kwargs(value: Any) -> dict[str, Any]:
    """
    Evaluate ``policy_kwargs`` the way rl_zoo3 does (a string is Python, with ``nn`` and ``th`` in scope).

    :param value: the YAML value, a dict or a string such as ``"dict(net_arch=[64, 64])"``
    :return: the keyword arguments as a dict
    """
    if isinstance(value, str):
        value = eval(value, dict(vars(zoo_exp_manager)))
    if not isinstance(value, dict):
        raise TypeError(f"expected a dict, got {type(value).__name__}")
    return value


def _wrapper_names(value: Any) -> list[Any]:
    """The class names listed in an ``env_wrapper`` / ``callback`` value (a name, a {name: kwargs}, or a list)."""
    entries = value if isinstance(value, list) else [value]
    return [next(iter(entry)) if isinstance(entry, dict) and len(entry) == 1 else entry for entry in entries]


def check_entry(hyperparams: dict[str, Any], algo: str) -> None:
    """
    Check one YAML entry before rl_zoo3 uses it.

    :param hyperparams: the entry (after ``-params`` overrides)
    :param algo: the algorithm name (a key of ``ALGOS``)
    :raise HyperparameterError: naming the key that is unknown, missing or has a value that cannot be used
    """
    accepted = ZOO_KEYS | _constructor_parameters(ALGOS[algo])
    for key, value in hyperparams.items():
        if key in COMMAND_LINE_KEYS:
            raise HyperparameterError(f"key '{key}': set it on the command line ({COMMAND_LINE_KEYS[key]})")
        if key not in accepted:
            close = difflib.get_close_matches(key, sorted(accepted), n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise HyperparameterError(f"key '{key}': not a hyperparameter of {ALGOS[algo].__name__}{hint}")
        try:
            _check_value(key, value)
        except Exception as error:
            raise HyperparameterError(f"key '{key}': invalid value {value!r}: {error}") from error
    if "policy" not in hyperparams:
        raise HyperparameterError("key 'policy': missing (e.g. policy: 'MlpPolicy')")
    if "n_timesteps" not in hyperparams:
        raise HyperparameterError("key 'n_timesteps': missing (-n overrides it, but rl_zoo3 needs it)")


def _check_value(key: str, value: Any) -> None:
    if key == "policy_kwargs":
        evaluate_policy_kwargs(value)
    elif key in SCHEDULE_KEYS and isinstance(value, str):
        schedule, _, initial_value = value.partition("_")
        if schedule != "lin":
            raise ValueError("expected a number or a linear schedule lin_<initial value>")
        float(initial_value)
    elif key == "n_timesteps":
        int(value)
    elif key in NUMBER_KEYS:
        _check_number(value, *NUMBER_KEYS[key])
    elif key == "n_bins":
        if not isinstance(value, int) or value < 2:
            raise ValueError("expected an integer >= 2")
    elif key == "categorical":
        if not (
            value is None
            or isinstance(value, bool)
            or (isinstance(value, list) and all(isinstance(k, int) and not isinstance(k, bool) for k in value))
        ):
            raise ValueError("expected true (every integer dimension), false (none) or a list of dimension indices")
    elif key in ("env_wrapper", "vec_env_wrapper", "callback") and value is not None:
        for name in _wrapper_names(value):
            if isinstance(name, str):
                module, _, attribute = name.rpartition(".")
                getattr(importlib.import_module(module), attribute)


def _check_number(value: Any, kind: str, low: float, high: float, low_included: bool) -> None:
    """A number of the right kind in ``[low, high]`` (``(low, high]`` unless ``low_included``)."""
    integral = isinstance(value, int) or (isinstance(value, float) and value.is_integer() and kind == "int")
    if isinstance(value, bool) or not isinstance(value, (int, float)) or (kind == "int" and not integral):
        raise ValueError(f"expected {'an integer' if kind == 'int' else 'a number'}")
    if not (low <= value <= high) or (value == low and not low_included):
        bracket = "[" if low_included else "("
        raise ValueError(f"expected a value in {bracket}{low:g}, {high:g}]")


def select_entry(hyperparams_dict: dict[str, Any], env_id: str, is_atari: bool) -> tuple[str, dict[str, Any]]:
    """The entry rl_zoo3 will pick: the env id, else ``atari`` for Atari games, else ``default``."""
    for name in (env_id, "atari" if is_atari else None, "default"):
        if name is not None and name in hyperparams_dict:
            return name, hyperparams_dict[name]
    raise HyperparameterError(f"no entry '{env_id}' and no 'default' entry")


# ---------------------------------------------------------------------------------------------------------------
# The experiment manager


class IntegerExperimentManager(ExperimentManager):
    """
    rl_zoo3's ``ExperimentManager`` with the project's defaults.

    * Without ``-conf``, the integer algorithms, ``sac`` and ``ppo`` read ``sb3_intsac/hyperparams/<algo>.yml``.
    * The YAML entry is checked first; an error names the file, the entry and the key.
    * For a Box action space, ``n_bins`` (``--n-bins``, else the entry's ``n_bins``, else 17) sets
      ``policy_kwargs["n_bins"]`` of an integer algorithm and wraps the env of ``ppo`` in
      :class:`~sb3_intsac.wrappers.Discretize`; it is recorded as ``n_bins`` in the run's ``config.yml``.

    :param args: the parsed command line (with ``n_bins``)
    :param algo: algorithm name
    :param env_id: environment id
    :param args_and_kwargs: everything else, as for rl_zoo3's ``ExperimentManager``
    """

    def __init__(self, args: argparse.Namespace, algo: str, env_id: str, *args_and_kwargs, **kwargs) -> None:
        if kwargs.get("config") is None and algo in OWN_ALGOS:
            kwargs["config"] = str(HYPERPARAMS_DIR / f"{algo}.yml")
        super().__init__(args, algo, env_id, *args_and_kwargs, **kwargs)
        self.n_bins_argument: int | None = getattr(args, "n_bins", None)
        self.categorical_argument: bool | list[int] | None = getattr(args, "categorical", None)
        self.discount_range: tuple[float, float] | None = getattr(args, "discount_range", None)

    def create_envs(self, n_envs: int, eval_env: bool = False, no_log: bool = False) -> Any:
        """
        rl_zoo3's envs; for an integer algorithm the evaluation env is wrapped the way the model wraps its
        training env (:meth:`~sb3_intsac.common.IntegerActionsMixin.wrap_eval_env`), so that ``EvalCallback``
        can copy the ``VecNormalize`` statistics (and has no reason to warn that the two envs differ).
        """
        env = super().create_envs(n_envs, eval_env=eval_env, no_log=no_log)
        if eval_env and self.algo in INTEGER_ALGORITHMS:
            return INTEGER_ALGORITHMS[self.algo].wrap_eval_env(env)
        return env

    def _maybe_normalize(self, env: Any, eval_env: bool) -> Any:
        """
        rl_zoo3's ``VecNormalize`` wrapping; of a masked observation (:meth:`_apply_masks`) it normalizes the env's
        own observation and not the mask (``norm_obs_keys``, unless the entry names them).
        """
        if self.normalize and is_masked_space(env.observation_space) and "norm_obs_keys" not in self.normalize_kwargs:
            self.normalize_kwargs = {**self.normalize_kwargs, "norm_obs_keys": unmasked_keys(env.observation_space)}
        return super()._maybe_normalize(env, eval_env)

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        is_yaml = self.config.endswith((".yml", ".yaml"))
        if is_yaml:
            self._check_yaml_file()
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        if is_yaml:
            self._check_entry(hyperparams)
        self._apply_n_bins(hyperparams, saved_hyperparams)
        if self.categorical_argument is not None:  # the constructor's argument, recorded in config.yml as one
            if self.algo not in INTEGER_ALGORITHMS:
                raise HyperparameterError(
                    f"--categorical: {self.algo} has no integer critic input to choose (only {', '.join(INTEGER_ALGORITHMS)})"
                )
            hyperparams["categorical"] = saved_hyperparams["categorical"] = self.categorical_argument
        if self.algo in INTEGER_ALGORITHMS:
            self._apply_masks(hyperparams, saved_hyperparams)
        return hyperparams, saved_hyperparams

    def _apply_masks(self, hyperparams: dict[str, Any], saved_hyperparams: dict[str, Any]) -> None:
        """
        An env with invalid-action masks (``action_masks()``): :class:`~sb3_intsac.masks.ActionMaskObservation` is
        its last env wrapper (inside the VecEnv, so that an episode's last state keeps its mask), recorded in
        ``config.yml`` like any wrapper, so that ``enjoy`` and ``-i`` use it too.
        """
        env_wrapper = hyperparams.get("env_wrapper")
        wrappers = [] if env_wrapper is None else list(env_wrapper) if isinstance(env_wrapper, list) else [env_wrapper]
        if any(_wrapper_names(wrapper) == [MASK_WRAPPER] for wrapper in wrappers):
            return  # a reused config.yml lists it already
        env = self._probe_env(hyperparams)
        try:
            masked = needs_mask_observation(env)
        finally:
            env.close()
        if masked:
            print(f"{self.env_name.gym_id} has action masks: training with them ({MASK_WRAPPER})")
            hyperparams["env_wrapper"] = saved_hyperparams["env_wrapper"] = [*wrappers, MASK_WRAPPER]

    def _check_yaml_file(self) -> None:
        try:
            with open(self.config) as file:
                hyperparams_dict = yaml.safe_load(file)
        except (OSError, yaml.YAMLError) as error:
            raise HyperparameterError(f"{self.config}: {error}") from error
        if not isinstance(hyperparams_dict, dict):
            raise HyperparameterError(f"{self.config}: expected a mapping from env ids to hyperparameters")
        try:
            name, entry = select_entry(hyperparams_dict, self.env_name.gym_id, self._is_atari)
            if not isinstance(entry, dict):
                raise HyperparameterError(f"expected a mapping of hyperparameters, got {entry!r}")
        except HyperparameterError as error:
            raise HyperparameterError(f"{self.config}: {error}") from error
        self._entry_name = name

    def _check_entry(self, hyperparams: dict[str, Any]) -> None:
        try:
            check_entry(hyperparams, self.algo)
        except HyperparameterError as error:
            raise HyperparameterError(f"{self.config}: entry '{self._entry_name}': {error}") from error

    def _apply_n_bins(self, hyperparams: dict[str, Any], saved_hyperparams: dict[str, Any]) -> None:
        # n_bins is the launcher's key, never a constructor argument
        entry_n_bins = hyperparams.pop("n_bins", None)
        saved_hyperparams.pop("n_bins", None)
        if self.algo in INTEGER_ALGORITHMS:
            self._apply_n_bins_integer(hyperparams, saved_hyperparams, entry_n_bins)
        elif self.algo == "ppo":
            self._apply_n_bins_ppo(hyperparams, saved_hyperparams, entry_n_bins)
        else:
            self._n_bins_ignored("it has no discrete policy")

    def _apply_n_bins_integer(
        self, hyperparams: dict[str, Any], saved_hyperparams: dict[str, Any], entry_n_bins: int | None
    ) -> None:
        """An integer algorithm on a Box: the grid goes into ``policy_kwargs["n_bins"]`` (an entry's ``nvec`` is kept)."""
        policy_kwargs = evaluate_policy_kwargs(hyperparams.get("policy_kwargs", {}))
        if "nvec" in policy_kwargs:
            if self.n_bins_argument is not None:
                raise HyperparameterError(f"{self.config}: policy_kwargs sets nvec; drop it or --n-bins")
            return
        if not isinstance(self._probe_action_space(hyperparams), spaces.Box):
            self._n_bins_ignored("its action space is not a Box")
            return
        n_bins = self._grid(entry_n_bins or policy_kwargs.get("n_bins"))
        hyperparams["policy_kwargs"] = {**policy_kwargs, "n_bins": n_bins}
        saved_hyperparams["n_bins"] = n_bins

    def _apply_n_bins_ppo(
        self, hyperparams: dict[str, Any], saved_hyperparams: dict[str, Any], entry_n_bins: int | None
    ) -> None:
        """PPO on a Box: the launcher's :class:`~sb3_intsac.wrappers.Discretize` is the last env wrapper."""
        # The launcher owns the Discretize wrapper (a reused config.yml lists it): probe the env without it
        env_wrapper = _without_discretize(hyperparams.get("env_wrapper"))
        if "env_wrapper" in hyperparams:
            hyperparams["env_wrapper"] = saved_hyperparams["env_wrapper"] = env_wrapper or None
        if not isinstance(self._probe_action_space(hyperparams), spaces.Box):
            self._n_bins_ignored("its action space is not a Box")
            return
        n_bins = self._grid(entry_n_bins)
        env_wrapper = [*env_wrapper, {DISCRETIZE_WRAPPER: {"n_bins": n_bins}}]
        hyperparams["env_wrapper"] = saved_hyperparams["env_wrapper"] = env_wrapper
        saved_hyperparams["n_bins"] = n_bins

    def _grid(self, entry_n_bins: int | None) -> int:
        """
        The grid of a Box action space: the trained model's when continuing one (``-i``), else ``--n-bins``,
        else the entry's, else :data:`DEFAULT_N_BINS`; printed.

        :raise HyperparameterError: ``--n-bins`` differs from the grid of the model given with ``-i``
        """
        trained = trained_n_bins(self.trained_agent, self.algo) if self.continue_training else None
        if trained is not None and self.n_bins_argument is not None and self.n_bins_argument != trained:
            raise HyperparameterError(
                f"--n-bins {self.n_bins_argument}: the model {self.trained_agent} was trained "
                f"on a grid of {trained} points; drop --n-bins or give --n-bins {trained}"
            )
        n_bins = trained or self.n_bins_argument or entry_n_bins or DEFAULT_N_BINS
        print(
            f"Discretizing the Box action space into {n_bins} bins per dimension"
            + (" (the grid of the model being continued)" if trained is not None else "")
        )
        return n_bins

    def _n_bins_ignored(self, reason: str) -> None:
        if self.n_bins_argument is not None:
            print(f"--n-bins ignored for {self.algo} on {self.env_name.gym_id}: {reason}")

    def _probe_action_space(self, hyperparams: dict[str, Any]) -> spaces.Space:
        """The action space the agent would see without discretization: one env, with the entry's kwargs and wrappers."""
        env = self._probe_env(hyperparams)
        try:
            return env.action_space
        finally:
            env.close()

    def _probe_env(self, hyperparams: dict[str, Any]) -> gym.Env:
        """One env, with the entry's kwargs and wrappers (the caller closes it)."""
        env_kwargs = hyperparams.get("env_kwargs", self.env_kwargs) or {}
        wrapper = get_wrapper_class(hyperparams)
        env = gym.spec(self.env_name.gym_id).make(**env_kwargs)
        return wrapper(env) if wrapper is not None else env

    def learn(self, model: Any) -> None:
        """
        rl_zoo3's training loop; with ``-i`` (continue training) the run goes on where the saved model stopped.

        rl_zoo3 restarts a loaded model at step 0 (``num_timesteps`` and the learning-rate schedule reset). Here
        ``-n`` is the run's total budget: a model saved at step ``k`` trains ``n - k`` more steps with
        ``reset_num_timesteps=False``, so ``num_timesteps``, the schedule's progress (``1 - steps / n``) and
        warm-up (``learning_starts``) continue; the replay buffer is loaded when it was saved beside the model
        (rl_zoo3's ``--save-replay-buffer``).
        """
        if not isinstance(model, IntegerActionsMixin):  # which warns itself
            warn_if_no_gradient_step(
                model,
                self.n_timesteps - (model.num_timesteps if self.continue_training else 0),
                reset_num_timesteps=not self.continue_training,
            )
        # SIGTERM (timeout, Slurm, docker stop) ends training at the next step, and the model is saved as after Ctrl-C
        with stop_on_signals(signal.SIGTERM) as request:
            self.callbacks.append(StopTrainingOnRequest(request))
            try:
                self._learn(model)
            finally:
                self.callbacks.pop()
        if request:
            print(f"{request.signal}: training stopped at step {model.num_timesteps}; the model is saved as after Ctrl-C")
        print(self.outcome(model), flush=True)

    def outcome(self, model: Any) -> str:
        """
        The run's last line: what was trained, for how many steps, and its last evaluation (rl_zoo3's
        ``EvalCallback``, with ``--eval-freq``), so that a run ends on its score rather than on a log table.

        :param model: the trained model
        :return: e.g. ``"Trained intsac on Pendulum-v1 for 6000 steps; last evaluation (step 6000, 10 episodes,
            deterministic): -170.31 +- 98.20; the model goes to logs/intsac/Pendulum-v1_1"``
        """
        line = f"Trained {self.algo} on {self.env_name.gym_id} for {model.num_timesteps} steps"
        evaluations = [c for c in self.callbacks if isinstance(c, EvalCallback) and c.evaluations_results]
        if evaluations:
            callback = evaluations[-1]
            returns = np.asarray(callback.evaluations_results[-1], dtype=float)
            line += (
                f"; last evaluation (step {callback.evaluations_timesteps[-1]}, {len(returns)} episodes, "
                f"{'deterministic' if callback.deterministic else 'stochastic'}): "
                f"{returns.mean():.2f} +- {returns.std():.2f}"
            )
        else:
            line += "; no evaluation (--eval-freq off): enjoy or evaluate_policy scores it"
        return f"{line}; the model goes to {self.save_path}"

    def _learn(self, model: Any) -> None:
        """rl_zoo3's ``learn``, continued from the saved model's step with ``-i``."""
        if not self.continue_training:
            return super().learn(model)
        done = int(model.num_timesteps)
        if done >= self.n_timesteps:
            print(
                f"The model has trained {done} steps, not fewer than -n {self.n_timesteps}: nothing to train "
                "(give the total budget with -n)"
            )
            return None
        print(f"Continuing training at step {done} of {self.n_timesteps}")
        warm_up = {}
        buffer = getattr(model, "replay_buffer", None)
        if buffer is not None:
            end_stored_episodes(buffer)  # training goes on with a new episode: no n-step return runs across
        if buffer is not None and buffer.size() == 0 and getattr(model, "learning_starts", 0) > 0:
            # saved without its replay buffer: past learning_starts, SAC would train at once on 1, 2, 3 transitions
            warm_up = {"learning_starts": done + model.learning_starts}
            print(
                f"The model was saved without its replay buffer (rl_zoo3's --save-replay-buffer): a fresh warm-up "
                f"of {model.learning_starts} steps (learning_starts) fills it before training goes on"
            )
        # rl_zoo3 calls model.learn(self.n_timesteps, ...): for this call only, the remaining steps, not reset
        model.learn = functools.partial(type(model).learn, model, reset_num_timesteps=False)
        try:
            with _patched(self, {"n_timesteps": self.n_timesteps - done}), _patched(model, warm_up):
                return super().learn(model)
        finally:
            del model.learn  # the class's method again (and nothing extra in what rl_zoo3 saves next)

    def hyperparameters_optimization(self) -> None:
        """
        rl_zoo3's Optuna loop, with two additions to every trial's sample.

        * Unless the entry sets ``normalize``, the trial also chooses the observation normalization
          (``normalize`` among :data:`NORMALIZE_CHOICES`, rl_zoo3's own values, so that ``--trial-id`` and a YAML
          entry written from the trial use it as they would the entry's), for every algorithm alike.
        * For an integer algorithm, ``policy_kwargs`` that the sampler does not touch (``n_bins``) are kept: rl_zoo3
          replaces the entry's ``policy_kwargs`` by the sampled ones.
        * With ``--discount-range LOW HIGH`` the discount is searched over ``[LOW, HIGH]`` instead of the
          sampler's own range (rl_zoo3's 0.97..0.9999 for every algorithm), for every algorithm alike: the
          sampler's ``one_minus_gamma`` draws from ``[1 - HIGH, 1 - LOW]``, log-uniform as before
          (:class:`DiscountRangeTrial`). A task's horizon decides it: PowerGym's days are 24 steps long.
        """
        with _patched(HYPERPARAMS_SAMPLER, {self.algo: self._sampler()}, item=True):
            return super().hyperparameters_optimization()

    def _sampler(self) -> Callable[..., dict[str, Any]]:
        """The algorithm's Optuna sampler with the additions of :meth:`hyperparameters_optimization`."""
        sample = HYPERPARAMS_SAMPLER[self.algo]
        integer = self.algo in INTEGER_ALGORITHMS
        fixed_policy_kwargs = dict(self._hyperparams.get("policy_kwargs") or {}) if integer else {}
        search_normalize = not self.normalize

        discount_range = self.discount_range

        def sample_with_task_params(trial: optuna.Trial, *args: Any) -> dict[str, Any]:
            if discount_range is None:
                sampled = sample(trial, *args)
            else:
                ranged = DiscountRangeTrial(trial, *discount_range)
                sampled = sample(cast(optuna.Trial, ranged), *args)  # the trial, but for the discount
                if not ranged.searched:
                    raise HyperparameterError(
                        f"--discount-range: the {self.algo} sampler searches no discount (no one_minus_gamma)"
                    )
            if fixed_policy_kwargs:
                sampled["policy_kwargs"] = {**fixed_policy_kwargs, **sampled.get("policy_kwargs", {})}
            if search_normalize:
                self.normalize, self.normalize_kwargs = False, {}
                choice = {"normalize": trial.suggest_categorical("normalize", NORMALIZE_CHOICES)}
                if "gamma" in sampled:  # VecNormalize's discount follows the sampled one, as rl_zoo3 does
                    choice["gamma"] = sampled["gamma"]
                self._preprocess_normalization(choice)  # rl_zoo3's own reading of the key
            return sampled

        return sample_with_task_params


class DiscountRangeTrial:
    """
    An Optuna trial whose ``one_minus_gamma`` (the discount of rl_zoo3's samplers and of
    :func:`sample_intsac_params`, ``gamma = 1 - one_minus_gamma``) is drawn from ``[1 - high, 1 - low]``.

    Everything else goes to ``trial`` unchanged, so the trial's parameters, the study's journal and a YAML entry
    written from it are the sampler's own (``one_minus_gamma``, converted to ``gamma`` as always).

    :param trial: the trial the sampler was given
    :param low: the smallest discount, in (0, 1)
    :param high: the largest discount, in (low, 1)
    """

    NAME = "one_minus_gamma"

    def __init__(self, trial: optuna.Trial, low: float, high: float):
        check_discount_range(low, high)
        self._trial, self.low, self.high = trial, low, high
        self.searched = False

    def suggest_float(self, name: str, low: float, high: float, *, step: float | None = None, log: bool = False) -> float:
        """``trial.suggest_float``, over ``[1 - self.high, 1 - self.low]`` for the discount."""
        if name == self.NAME:
            self.searched = True
            low, high = 1 - self.high, 1 - self.low
        return self._trial.suggest_float(name, low, high, step=step, log=log)

    def __getattr__(self, name: str) -> Any:
        return getattr(self._trial, name)


def check_discount_range(low: float, high: float) -> None:
    """
    :raise HyperparameterError: unless ``0 < low < high < 1``
    """
    if not 0 < low < high < 1:
        raise HyperparameterError(f"--discount-range {low:g} {high:g}: expected 0 < LOW < HIGH < 1")


def trained_n_bins(path: str, algo: str) -> int | None:
    """
    The grid of a saved model on a Box env: an integer algorithm's ``policy_kwargs["n_bins"]``, or the (uniform)
    ``nvec`` of PPO's discretized action space; None when it has none.

    :param path: a model ``.zip``
    :param algo: an integer algorithm's name or ``ppo``
    """
    from stable_baselines3.common.save_util import load_from_zip_file

    data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    if algo in INTEGER_ALGORITHMS:
        return (data or {}).get("policy_kwargs", {}).get("n_bins")
    space = (data or {}).get("action_space")
    nvec = getattr(space, "nvec", None)
    return int(nvec.flat[0]) if nvec is not None and len(set(nvec.flat)) == 1 else None


def _without_discretize(env_wrapper: Any) -> list[Any]:
    """``env_wrapper`` as a list, without ``Discretize``."""
    wrappers = [] if env_wrapper is None else list(env_wrapper) if isinstance(env_wrapper, list) else [env_wrapper]
    return [wrapper for wrapper in wrappers if _wrapper_names(wrapper) != [DISCRETIZE_WRAPPER]]


# ---------------------------------------------------------------------------------------------------------------
# The command line


def _check_env(parser: argparse.ArgumentParser, env_id: str, gym_packages: list[str]) -> None:
    for module in gym_packages:
        importlib.import_module(module)
    registered = sorted(gym.envs.registry.keys())
    if env_id not in registered:
        close = difflib.get_close_matches(env_id, registered, n=3)
        hint = f" (did you mean {', '.join(close)}?)" if close else ""
        parser.error(f"argument --env: unknown environment '{env_id}'{hint}\nRegistered environments: {', '.join(registered)}")


def _check_run_exists(parser: argparse.ArgumentParser, parsed: argparse.Namespace) -> None:
    """``enjoy`` needs a trained run: look it up as rl_zoo3's ``enjoy`` will, and say so plainly if there is none."""
    from rl_zoo3.utils import get_model_path

    try:
        with contextlib.redirect_stdout(io.StringIO()):  # "Loading latest experiment, id=..." comes again later
            _, model_path, _ = get_model_path(
                parsed.exp_id,
                parsed.folder,
                parsed.algo,
                parsed.env,
                parsed.load_best,
                parsed.load_checkpoint,
                parsed.load_last_checkpoint,
            )
    except (AssertionError, ValueError) as error:
        if "rl-trained-agents" not in parsed.folder:  # rl_zoo3 downloads those from the hub
            parser.error(f"{error} (train one with python -m sb3_intsac.train, or give -f / --exp-id)")
        return
    _check_model_file(parser, str(model_path), "the model")


def _check_model_file(parser: argparse.ArgumentParser, path: str, what: str) -> None:
    """A model file must exist and be a zip archive (what SB3 saves): else one error line, exit 2."""
    if not os.path.isfile(path):
        parser.error(f"{what} {path} does not exist")
    if not path.endswith(".zip") or not zipfile.is_zipfile(path):
        parser.error(
            f"{what} {path} is not a model SB3 can load: not a zip archive (a truncated or corrupt file, or not a model)"
        )


def _parse_categorical(parser: argparse.ArgumentParser, values: list[str]) -> bool | list[int]:
    """``--categorical all`` / ``none`` / ``K ...`` as the constructor's ``categorical``."""
    if len(values) == 1 and values[0] in ("all", "none"):
        return values[0] == "all"
    try:
        return [int(value) for value in values]
    except ValueError:
        parser.error(f"argument --categorical: expected all, none or dimension indices, got {' '.join(values)}")


def make_parser_class(command: str) -> type[argparse.ArgumentParser]:
    """
    An ``ArgumentParser`` for rl_zoo3's ``train()`` / ``enjoy()`` that knows the launcher's extras.

    :param command: ``"train"`` (adds ``--n-bins``) or ``"enjoy"`` (looks for runs in ``logs`` by default)
    :return: the parser class
    """

    class LauncherArgumentParser(argparse.ArgumentParser):
        def parse_args(self, args=None, namespace=None):  # type: ignore[override]
            if command == "train":
                # One torch thread unless asked otherwise: as fast alone as PyTorch's one per core for SAC's small
                # matrices, and several times faster beside any other process (docs/training.md, Threads)
                self.set_defaults(num_threads=1)
                self.add_argument(
                    "--n-bins",
                    type=int,
                    default=None,
                    help="Grid points per dimension of a Box action space for intsac, inttqc, intcrossq and ppo "
                    f"(default: the entry's n_bins, else {DEFAULT_N_BINS})",
                )
                self.add_argument(
                    "--categorical",
                    nargs="+",
                    metavar="all|none|K",
                    default=None,
                    help="For intsac, inttqc and intcrossq: the integer dimensions whose one-hot the critic sees "
                    "(unordered choices): all, none, or their indices (default: the entry's categorical, else the "
                    "action space's: categorical for Discrete, ordinal otherwise)",
                )
                self.add_argument(
                    "--discount-range",
                    type=float,
                    nargs=2,
                    metavar=("LOW", "HIGH"),
                    default=None,
                    help="With -optimize: search the discount gamma over [LOW, HIGH] (log-uniform in 1 - gamma) "
                    "instead of the sampler's 0.97..0.9999, for every algorithm",
                )
            else:
                self.set_defaults(folder="logs")
            parsed = super().parse_args(args, namespace)
            if command == "train" and parsed.n_bins is not None and parsed.n_bins < 2:
                self.error("argument --n-bins: must be at least 2")
            # rl_zoo3 reads any -n below 1 as "the entry's budget" (its default is -1): a 0 or -5 given by hand
            # would silently train the entry's whole budget
            if command == "train" and parsed.n_timesteps != -1 and parsed.n_timesteps < 1:
                self.error(
                    f"argument -n/--n-timesteps: must be at least 1, not {parsed.n_timesteps} (leave it out "
                    "for the entry's n_timesteps)"
                )
            if command == "train" and parsed.categorical is not None:
                parsed.categorical = _parse_categorical(self, parsed.categorical)
            if command == "train" and parsed.discount_range is not None:
                if not parsed.optimize_hyperparameters:
                    self.error("argument --discount-range: only with -optimize (a run's discount is its gamma)")
                try:
                    check_discount_range(*parsed.discount_range)
                except HyperparameterError as error:
                    self.error(f"argument {error}")
            _check_env(self, str(parsed.env), parsed.gym_packages)
            if command == "train" and parsed.trained_agent:
                _check_model_file(self, parsed.trained_agent, "argument -i/--trained-agent:")
            if command == "enjoy":
                _check_run_exists(self, parsed)
            return parsed

    return LauncherArgumentParser


@contextlib.contextmanager
def _patched(target: Any, values: dict[str, Any], item: bool = False) -> Iterator[None]:
    """Temporarily set attributes (or items, with ``item=True``) of ``target``."""
    get: Callable = target.__getitem__ if item else lambda name: getattr(target, name)
    put: Callable = target.__setitem__ if item else lambda name, value: setattr(target, name, value)
    old = {name: get(name) for name in values}
    for name, value in values.items():
        put(name, value)
    try:
        yield
    finally:
        for name, value in old.items():
            put(name, value)


class EnjoyLoader:
    """What ``enjoy`` loads an integer algorithm with: its ``load`` without the memory of a replay buffer.

    rl_zoo3's ``enjoy`` loads its own off-policy algorithms with ``buffer_size=1`` (evaluating needs no replay
    buffer); its list of them is local to ``enjoy()``, so the integer algorithms get the same through this.

    :param algorithm: the integer algorithm class
    """

    def __init__(self, algorithm: type[IntegerActionsMixin]):
        self.algorithm = algorithm

    def load(self, path: Any, *args: Any, **kwargs: Any) -> Any:
        """The algorithm's ``load`` with ``buffer_size=1`` unless given; returns a model of that algorithm."""
        kwargs.setdefault("buffer_size", 1)
        return self.algorithm.load(path, *args, **kwargs)


def run(command: str) -> None:
    """
    Run rl_zoo3's ``train()`` or ``enjoy()`` with the integer algorithms registered and the launcher's defaults.

    :param command: ``"train"`` or ``"enjoy"``
    """
    register_algorithm()
    import_env_packages()
    module = importlib.import_module(f"rl_zoo3.{command}")
    argparse_module = types.SimpleNamespace(**vars(argparse))
    argparse_module.ArgumentParser = make_parser_class(command)
    patches: dict[str, Any] = {"argparse": argparse_module}
    if command == "train":
        patches["ExperimentManager"] = IntegerExperimentManager
    else:
        patches["ALGOS"] = {**ALGOS, **{name: EnjoyLoader(algorithm) for name, algorithm in INTEGER_ALGORITHMS.items()}}
    try:
        from sb3_intsac.envs.powergym import PowerGymDataError, PowerGymDownloadError

        data_errors: tuple[type[Exception], ...] = (PowerGymDataError, PowerGymDownloadError)
    except ImportError:  # no powergym extra: no PowerGym env either
        data_errors = ()
    with _patched(module, patches):
        try:
            getattr(module, command)()
        except HyperparameterError as error:
            print(f"error: {error}", file=sys.stderr)
            sys.exit(2)
        except data_errors as error:  # the env's data: its own clear message, not a traceback before it
            print(f"error: {error}", file=sys.stderr)
            sys.exit(1)

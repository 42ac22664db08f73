"""
rl_zoo3's ``ExperimentManager`` with the project's defaults (:class:`IntegerExperimentManager`): the shipped YAML
files, the checked entry, ``--n-bins`` and ``--categorical``, masks, continued runs and the Optuna additions.
"""

import argparse
import functools
import signal
from collections.abc import Callable
from typing import Any, cast

import gymnasium as gym
import numpy as np
import optuna
import yaml
from gymnasium import spaces
from rl_zoo3.exp_manager import ExperimentManager
from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER
from rl_zoo3.utils import get_wrapper_class
from stable_baselines3.common.callbacks import EvalCallback
from stable_baselines3.common.save_util import load_from_zip_file

from sb3_intsac.buffers import end_stored_episodes
from sb3_intsac.common import IntegerActionsMixin, warn_if_no_gradient_step
from sb3_intsac.family import HYPERPARAMS_DIR, INTEGER_ALGORITHMS
from sb3_intsac.masks import is_masked_space, needs_mask_observation, unmasked_keys
from sb3_intsac.samplers import NORMALIZE_CHOICES
from sb3_intsac.stopping import StopTrainingOnRequest, stop_on_signals
from sb3_intsac.zoo.entries import (
    HyperparameterError,
    check_discount_range,
    check_entry,
    evaluate_policy_kwargs,
    select_entry,
    wrapper_names,
)
from sb3_intsac.zoo.registry import DEFAULT_N_BINS, DISCRETIZE_WRAPPER, MASK_WRAPPER, OWN_ALGOS, patched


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
        if any(wrapper_names(wrapper) == [MASK_WRAPPER] for wrapper in wrappers):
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
            with patched(self, {"n_timesteps": self.n_timesteps - done}), patched(model, warm_up):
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
        with patched(HYPERPARAMS_SAMPLER, {self.algo: self._sampler()}, item=True):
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


def trained_n_bins(path: str, algo: str) -> int | None:
    """
    The grid of a saved model on a Box env: an integer algorithm's ``policy_kwargs["n_bins"]``, or the (uniform)
    ``nvec`` of PPO's discretized action space; None when it has none.

    :param path: a model ``.zip``
    :param algo: an integer algorithm's name or ``ppo``
    """
    data, _, _ = load_from_zip_file(path, load_data=True, device="cpu")
    if algo in INTEGER_ALGORITHMS:
        return (data or {}).get("policy_kwargs", {}).get("n_bins")
    space = (data or {}).get("action_space")
    nvec = getattr(space, "nvec", None)
    return int(nvec.flat[0]) if nvec is not None and len(set(nvec.flat)) == 1 else None


def _without_discretize(env_wrapper: Any) -> list[Any]:
    """``env_wrapper`` as a list, without ``Discretize``."""
    wrappers = [] if env_wrapper is None else list(env_wrapper) if isinstance(env_wrapper, list) else [env_wrapper]
    return [wrapper for wrapper in wrappers if wrapper_names(wrapper) != [DISCRETIZE_WRAPPER]]

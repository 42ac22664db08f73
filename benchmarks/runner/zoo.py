"""The launcher's experiment manager with the benchmark's settings (SAC's update-to-data ratio, Gumbel-Rao),
the callback that checkpoints a run, and the evaluation that records each episode's ``info`` terms."""

import argparse
import json
import os
from collections.abc import Callable
from fractions import Fraction
from typing import Any

import numpy as np
import yaml
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from benchmarks.runner.algos import SAC_ALGOS, Run, parse_algo
from sb3_intsac.family import INTEGER_ALGORITHMS
from sb3_intsac.zoo import IntegerExperimentManager, evaluate_policy_kwargs


def scaled_update_schedule(train_freq: Any, gradient_steps: Any, ratio: float) -> tuple[int, int]:
    """
    ``(train_freq, gradient_steps)`` for ``ratio`` gradient steps per env step.

    The entry's ``train_freq`` is kept when ``train_freq * ratio`` is a whole number (8 and 0.25 give 8 and 2);
    otherwise ``ratio`` is written as a fraction ``p / q`` (denominator at most 64) and the result is ``(q, p)``.

    :param train_freq: the entry's ``train_freq`` (an int; SB3's default is 1)
    :param gradient_steps: the entry's ``gradient_steps`` (unused: the ratio replaces it)
    :param ratio: gradient steps per env step, > 0
    :return: the new ``(train_freq, gradient_steps)``
    :raise ValueError: for a ``train_freq`` in episodes (``[n, "episode"]``) or a non-positive ratio
    """
    if ratio <= 0:
        raise ValueError(f"the update-to-data ratio must be positive, got {ratio}")
    if not isinstance(train_freq, int):
        raise ValueError(f"cannot set an update-to-data ratio with train_freq={train_freq!r}: give it in steps")
    if float(train_freq * ratio).is_integer():
        return train_freq, int(train_freq * ratio)
    fraction = Fraction(ratio).limit_denominator(64)
    return fraction.denominator, fraction.numerator


def update_to_data(train_freq: Any, gradient_steps: Any) -> float | None:
    """Gradient steps per env step of SB3's off-policy ``train_freq`` / ``gradient_steps`` (None if in episodes)."""
    if not isinstance(train_freq, int):
        return None
    return (train_freq if gradient_steps == -1 else gradient_steps) / train_freq


class BenchmarkExperimentManager(IntegerExperimentManager):
    """
    :class:`~sb3_intsac.zoo.IntegerExperimentManager` with two settings the YAML entries do not vary.

    After the YAML entry is read (and checked, and ``n_bins`` applied, exactly as ``python -m
    sb3_intsac.train`` does):

    * ``train_freq`` and ``gradient_steps`` of the SAC family (SAC, TQC, CrossQ and their integer versions) are
      replaced by :func:`scaled_update_schedule`
      (the old and new ratios are kept in :attr:`record`);
    * an integer algorithm's ``policy_kwargs`` get ``gumbel_rao_samples`` (the straight-through gradient averaged over that
      many Gumbel draws given the sampled integers; 1 is plain STGS), and with ``categorical_expectation`` (``-catx``)
      ``categorical_expectation=True``, both also kept in :attr:`record`.

    :param update_to_data: gradient steps per env step, or None to keep the entry's
    :param gumbel_rao_samples: Gumbel-Rao samples of integer SAC, or None to keep the entry's
    :param categorical_expectation: the actor's step on a categorical dimension is the expectation (``-catx``)
    :param args: as for :class:`~sb3_intsac.zoo.IntegerExperimentManager`
    :param kwargs: as for :class:`~sb3_intsac.zoo.IntegerExperimentManager`
    :raise ValueError: ``gumbel_rao_samples`` for an algorithm that is not integer
    """

    def __init__(
        self,
        *args,
        update_to_data: float | None = None,
        gumbel_rao_samples: int | None = None,
        categorical_expectation: bool = False,
        **kwargs,
    ) -> None:
        super().__init__(*args, **kwargs)
        if gumbel_rao_samples is not None and self.algo not in INTEGER_ALGORITHMS:
            raise ValueError(f"gumbel_rao_samples is a setting of the integer algorithms, not of {self.algo!r}")
        self.update_to_data = update_to_data
        self.gumbel_rao_samples = gumbel_rao_samples
        self.categorical_expectation = categorical_expectation
        self.record: dict[str, Any] = {}

    def read_hyperparameters(self) -> tuple[dict[str, Any], dict[str, Any]]:
        hyperparams, saved_hyperparams = super().read_hyperparameters()
        if self.algo in SAC_ALGOS:
            # SB3's defaults: train_freq=1, gradient_steps=1
            train_freq, gradient_steps = hyperparams.get("train_freq", 1), hyperparams.get("gradient_steps", 1)
            self.record["entry_update_to_data"] = update_to_data(train_freq, gradient_steps)
            if self.update_to_data is not None:
                train_freq, gradient_steps = scaled_update_schedule(train_freq, gradient_steps, self.update_to_data)
                for target in (hyperparams, saved_hyperparams):
                    target["train_freq"], target["gradient_steps"] = train_freq, gradient_steps
            self.record["update_to_data"] = update_to_data(train_freq, gradient_steps)
        added = {} if self.gumbel_rao_samples is None else {"gumbel_rao_samples": self.gumbel_rao_samples}
        if self.categorical_expectation:
            added["categorical_expectation"] = True
        if added:
            # the entry's policy_kwargs, a string (as rl_zoo3 reads it) or a dict (the launcher's grid evaluated it)
            policy_kwargs = {**evaluate_policy_kwargs(hyperparams.get("policy_kwargs", {})), **added}
            hyperparams["policy_kwargs"], saved_hyperparams["policy_kwargs"] = policy_kwargs, str(policy_kwargs)
            self.record.update(added)
        return hyperparams, saved_hyperparams


class CheckpointEvery(BaseCallback):
    """
    Save a checkpoint at the first rollout start after every ``every`` env steps.

    At a rollout's start the previous rollout's updates are done, so a checkpoint holds everything the run did
    up to ``num_timesteps``, the evaluations of those steps included.

    :param every: env steps between checkpoints
    :param save: what saves one (:func:`benchmarks.runner.checkpoint.save` with the run's arguments)
    :param start: ``num_timesteps`` when training (re)starts, already saved
    """

    def __init__(self, every: int, save: Callable[[], None], start: int) -> None:
        super().__init__()
        self.every, self.save, self.last = every, save, start

    def _on_rollout_start(self) -> None:
        steps = self.model.num_timesteps
        if steps // self.every > self.last // self.every:
            self.save()
            self.last = steps

    def _on_step(self) -> bool:
        return True


class EpisodeTerms:
    """
    Per evaluation episode, the sum over its steps of each numeric entry of the env's step ``info`` (PowerGym's
    reward terms, say): a callback of SB3's ``evaluate_policy``, which calls it after every counted step of
    every env with its locals (``i``, ``info``, ``done``).
    """

    def __init__(self) -> None:
        self._episodes: list[dict[str, float]] = []
        self._running: dict[int, dict[str, float]] = {}

    def __call__(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        totals = self._running.setdefault(locals_["i"], {})
        for key, value in locals_["info"].items():
            if isinstance(value, (bool, int, float, np.bool_, np.integer, np.floating)):
                totals[key] = totals.get(key, 0.0) + float(value)
        if locals_["done"]:
            self._episodes.append(self._running.pop(locals_["i"]))

    def take(self) -> dict[str, float]:
        """
        The mean over the episodes finished since the last call of each term that all of them have; then forget
        them (and any episode cut short).
        """
        episodes, self._episodes, self._running = self._episodes, [], {}
        keys = set.intersection(*(set(episode) for episode in episodes)) if episodes else set()
        return {key: sum(episode[key] for episode in episodes) / len(episodes) for key in sorted(keys)}


class TermsEvalCallback(EvalCallback):
    """SB3's ``EvalCallback`` that also sums each episode's ``info`` terms into :attr:`terms` (:class:`EpisodeTerms`)."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self.terms = EpisodeTerms()

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)  # evaluate_policy's per-step hook of EvalCallback
        self.terms(locals_, globals_)


def run_evaluation(
    run: Run, manager: Any, eval_env: Any, log_folder: str, callback_after_eval: Any = None
) -> TermsEvalCallback:
    """
    The evaluation of a run: SB3's ``EvalCallback`` (with the episodes' terms) on its evaluation env, every
    ``run.eval_freq`` env steps over ``run.eval_episodes`` episodes, deterministic where rl_zoo3 says.
    """
    return TermsEvalCallback(
        eval_env,
        n_eval_episodes=run.eval_episodes,
        eval_freq=max(run.eval_freq // manager.n_envs, 1),
        log_path=os.path.join(log_folder, "evaluations"),
        deterministic=manager.deterministic_eval,
        callback_after_eval=callback_after_eval,
        verbose=0,
    )


def experiment_manager(run: Run, log_folder: str) -> Any:
    """The RL Zoo experiment manager that builds a run (its YAML entry, ``--params``, wrappers, envs, seed)."""
    algo = parse_algo(run.algo)
    config = None
    if run.entry is not None:  # rl_zoo3's -conf: a file of {env id: entry}, in the run's own (temporary) folder
        config = os.path.join(log_folder, "entry.yml")
        with open(config, "w") as file:
            yaml.safe_dump({run.env: run.entry}, file, sort_keys=False)
    return BenchmarkExperimentManager(
        argparse.Namespace(algo=algo.zoo, env=run.env, seed=run.seed, n_bins=algo.n_bins, categorical=algo.categorical),
        algo.zoo,
        run.env,
        log_folder,
        config=config,
        n_timesteps=run.timesteps,
        eval_freq=-1,  # the runner's own EvalCallback, on the env rl_zoo3 builds for evaluation
        seed=run.seed,
        hyperparams=dict(run.params),
        env_kwargs=dict(run.env_kwargs),
        eval_env_kwargs=dict(run.eval_env_kwargs),
        verbose=0,
        update_to_data=run.update_to_data,
        gumbel_rao_samples=algo.gumbel_rao_samples,
        categorical_expectation=algo.categorical_expectation,
    )


def recorded_hyperparams(manager: Any, saved_hyperparams: dict[str, Any]) -> dict[str, Any]:
    """The hyperparameters as a result file and a checkpoint record them: rl_zoo3's, then the runner's changes."""
    return json.loads(json.dumps({**saved_hyperparams, **manager.record}, default=str))

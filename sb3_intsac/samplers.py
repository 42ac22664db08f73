"""
The Optuna search space of the integer algorithms (``python -m sb3_intsac.train -optimize``): rl_zoo3's off-policy
space plus the integer settings, one sampler per algorithm, and the converter from a trial's raw values to the
algorithm's arguments. :data:`sb3_intsac.family.ALGORITHMS` names each algorithm's sampler.
"""

from typing import Any

import optuna
from rl_zoo3.hyperparams_opt import convert_offpolicy_params


def sample_intsac_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Sampler for IntegerSAC hyperparameters: rl_zoo3's SAC space (learning rate, batch size, gamma, tau,
    train_freq, net_arch) plus the buffer size, ``learning_starts``, a fixed or automatic entropy coefficient
    (with the fraction of the maximal entropy to target), the Gumbel-Softmax temperature, the
    straight-through estimator (plain STGS, ``gumbel_rao_samples=1``, or Gumbel-Rao with 8 samples) and the
    critic's n-step return (SB3's ``n_steps``, :data:`N_STEPS_CHOICES`).

    Observation normalization is searched for every algorithm alike, by
    :meth:`IntegerExperimentManager.hyperparameters_optimization` (:data:`NORMALIZE_CHOICES`).

    :param trial: the Optuna trial
    :param n_actions: number of action dimensions (unused, kept for rl_zoo3's signature)
    :param n_envs: number of environments (unused)
    :param additional_args: rl_zoo3's extra arguments (unused: no HER for integer actions)
    :return: keyword arguments for ``IntegerSAC``
    """
    return convert_intsac_params(_sample_integer(trial))


def sample_inttqc_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Sampler for IntegerTQC: :func:`sample_intsac_params`'s space plus TQC's quantiles, as rl_zoo3 samples them
    for TQC (``n_quantiles`` 5..50, ``top_quantiles_to_drop_per_net`` 0..min(n_quantiles - 1, 5)).

    :return: keyword arguments for ``IntegerTQC``
    """
    sampled = _sample_integer(trial)
    sampled["n_quantiles"] = trial.suggest_int("n_quantiles", 5, 50)
    sampled["top_quantiles_to_drop_per_net"] = trial.suggest_int(
        "top_quantiles_to_drop_per_net", 0, min(sampled["n_quantiles"] - 1, 5)
    )
    return convert_intsac_params(sampled)


def sample_intcrossq_params(trial: optuna.Trial, n_actions: int, n_envs: int, additional_args: dict) -> dict[str, Any]:
    """
    Sampler for IntegerCrossQ: :func:`sample_intsac_params`'s space without ``tau`` (CrossQ has no target
    networks) and with CrossQ's ``policy_delay`` (1 or 3, CrossQ's default; rl_zoo3 has no CrossQ sampler).

    :return: keyword arguments for ``IntegerCrossQ``
    """
    sampled = _sample_integer(trial, tau=False)
    sampled["policy_delay"] = trial.suggest_categorical("policy_delay", [1, 3])
    return convert_intsac_params(sampled)


# The n-step returns searched for the integer algorithms: 1 is the one-step target of SAC's paper.
N_STEPS_CHOICES = (1, 2, 4, 8)


def _sample_integer(trial: optuna.Trial, tau: bool = True) -> dict[str, Any]:
    """The raw values of the integer algorithms' common space (see :func:`sample_intsac_params`)."""
    sampled = {
        "one_minus_gamma": trial.suggest_float("one_minus_gamma", 0.0001, 0.03, log=True),
        "learning_rate": trial.suggest_float("learning_rate", 1e-5, 0.002, log=True),
        # From 2**5=32 to 2**10=1024
        "batch_size_pow": trial.suggest_int("batch_size_pow", 5, 10),
        "buffer_size": trial.suggest_categorical("buffer_size", [10_000, 100_000, 1_000_000]),
        "train_freq": trial.suggest_int("train_freq", 1, 10),
        "learning_starts": trial.suggest_categorical("learning_starts", [100, 500, 2000]),
        **({"tau": trial.suggest_float("tau", 0.001, 0.08, log=True)} if tau else {}),
        "net_arch": trial.suggest_categorical("net_arch", ["small", "medium", "big"]),
        "ent_coef_mode": trial.suggest_categorical("ent_coef_mode", ["fixed", "auto"]),
        "gumbel_temperature": trial.suggest_float("gumbel_temperature", 0.1, 2.0, log=True),
        "gumbel_rao_samples": trial.suggest_categorical("gumbel_rao_samples", [1, 8]),
        # n-step returns (SB3's NStepReplayBuffer): the critic's target holds the next n rewards themselves
        "n_steps": trial.suggest_categorical("n_steps", N_STEPS_CHOICES),
    }
    if sampled["ent_coef_mode"] == "fixed":
        sampled["ent_coef"] = trial.suggest_float("ent_coef", 0.001, 0.3, log=True)
    else:
        sampled["target_entropy_fraction"] = trial.suggest_float("target_entropy_fraction", 0.05, 1.0)

    trial.set_user_attr("gamma", 1 - float(sampled["one_minus_gamma"]))  # type: ignore[arg-type]
    trial.set_user_attr("batch_size", 2 ** int(sampled["batch_size_pow"]))  # type: ignore[call-overload]
    return sampled


# Observation normalization, searched in every study whose entry does not set ``normalize`` (any algorithm):
# none, observations only (VecNormalize), observations and rewards. The values are rl_zoo3's YAML values.
NORMALIZE_CHOICES = (False, "dict(norm_obs=True, norm_reward=False)", True)


def convert_intsac_params(sampled_params: dict[str, Any]) -> dict[str, Any]:
    """
    Turn the raw values of an Optuna trial (see :func:`sample_intsac_params` and its TQC / CrossQ variants) into
    the integer algorithm's arguments.

    :param sampled_params: ``trial.params``
    :return: keyword arguments for ``IntegerSAC`` (``IntegerTQC``, ``IntegerCrossQ``)
    """
    params = dict(sampled_params)
    if params.pop("ent_coef_mode", "fixed") == "auto":
        params["ent_coef"] = "auto"
    policy_params = {key: params.pop(key) for key in ("gumbel_temperature", "gumbel_rao_samples") if key in params}
    hyperparams = convert_offpolicy_params(params)
    hyperparams["policy_kwargs"].update(policy_params)
    return hyperparams

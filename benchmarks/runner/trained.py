"""
A trained run of a results folder, for the probes that look at what a policy does: the run picked on the command
line (``--results --env --algo --seed --checkpoint-dir``), the model of its final checkpoint, its ``VecNormalize``
statistics, and the env it was evaluated on.
"""

import argparse
import pickle
import sys
from pathlib import Path
from typing import Any

import gymnasium as gym
from rl_zoo3.utils import ALGOS, get_wrapper_class

from benchmarks.runner import checkpoint
from benchmarks.runner.algos import parse_algo
from benchmarks.runner.results import read_results
from benchmarks.runner.spec import checkpoint_spec
from sb3_intsac.masks import ActionMaskObservation, needs_mask_observation
from sb3_intsac.zoo import import_env_packages, register_algorithm


def best_run(results_dir: Path, env_id: str, algo: str, seed: int | None = None) -> dict[str, Any]:
    """
    The result of ``algo`` on ``env_id`` with the best final return (or the one of ``seed``).

    :raise ValueError: no such finished run in the folder
    """
    results, _ = read_results(results_dir)
    found = [
        r
        for r in results
        if r["run"]["env"] == env_id and r["run"]["algo"] == algo and (seed is None or r["run"]["seed"] == seed)
    ]
    if not found:
        which = f"{algo} seed {seed}" if seed is not None else algo
        raise ValueError(f"no finished run of {which} on {env_id} in {results_dir}")
    return max(found, key=lambda result: result["curve"][-1]["mean"])


def add_run_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments that pick a trained run of a results folder: ``--results --env --algo --seed --checkpoint-dir``."""
    parser.add_argument("--results", type=Path, required=True, help="a benchmarks.compare results folder")
    parser.add_argument("--env", required=True, help="an env id of that folder")
    parser.add_argument("--algo", default="intsac", help="the integer learner (default intsac)")
    parser.add_argument("--seed", type=int, help="the run (default: the seed with the best final return)")
    parser.add_argument(
        "--checkpoint-dir",
        type=Path,
        default=checkpoint.default_checkpoint_dir(),
        help="where the runs' checkpoints are (benchmarks.compare's --checkpoint-dir)",
    )


def final_checkpoint(result: dict[str, Any], checkpoint_dir: Path) -> tuple[checkpoint.Checkpoint, Any]:
    """
    A run's final checkpoint, and its model (the run's algorithm, integer or continuous, on the CPU).

    :raise ValueError: the run has no usable final checkpoint (made before checkpoints, or deleted)
    """
    register_algorithm()  # rl_zoo3's algorithms, with the integer ones
    run = result["run"]
    run_dir = checkpoint.run_checkpoint_dir(checkpoint_dir, checkpoint_spec(run))
    found = checkpoint.latest(run_dir, checkpoint_spec(run), run["timesteps"], log=print)
    if found is None or found.num_timesteps < result["curve"][-1]["timesteps"]:
        raise ValueError(
            f"no final checkpoint of {run['env']} {run['algo']} seed {run['seed']} in {run_dir} "
            "(re-run its benchmarks.compare command with checkpoints to make one)"
        )
    return found, ALGOS[parse_algo(run["algo"]).zoo].load(found.model, device="cpu")


def load_policy(result: dict[str, Any], checkpoint_dir: Path) -> tuple[Any, Any]:
    """
    The model of a run's final checkpoint, and its ``VecNormalize`` statistics (None if it has none).

    :raise ValueError: the run has no usable checkpoint (made before checkpoints, or deleted)
    """
    found, model = final_checkpoint(result, checkpoint_dir)
    return model, checkpoint_statistics(found)


def chosen_policy(args: argparse.Namespace) -> tuple[dict[str, Any], Any, Any]:
    """
    The run that :func:`add_run_arguments` picked: its result, the model of its final checkpoint and its
    ``VecNormalize`` statistics (None if it has none); exits with status 2 and the reason where there is none.
    """
    import_env_packages()
    try:
        result = best_run(args.results, args.env, args.algo, args.seed)
        model, statistics = load_policy(result, args.checkpoint_dir)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    return result, model, statistics


def checkpoint_statistics(found: checkpoint.Checkpoint) -> Any:
    """A checkpoint's ``VecNormalize`` (its observation and return statistics); None where the run has none."""
    if found.vecnormalize is None:
        return None
    with open(found.vecnormalize, "rb") as file:
        return pickle.load(file)


def evaluation_env(result: dict[str, Any], **env_kwargs: Any) -> Any:
    """
    The env a run was evaluated on: ``gym.make`` with the run's evaluation env kwargs (updated by
    ``env_kwargs``), the env wrappers of its entry (``env_wrapper`` of its ``config.yml``, e.g.
    :class:`~sb3_intsac.FiniteHorizon`, whose hour is part of the model's observation) and the mask observation
    where the env has invalid-action masks.

    :param result: a result file's content (``run`` and ``hyperparams``)
    :param env_kwargs: keys that replace the run's evaluation env kwargs (e.g. ``dss_control=True``)
    :return: the env, not reset
    """
    env = gym.make(result["run"]["env"], **{**result["run"]["eval_env_kwargs"], **env_kwargs})
    wrapper = get_wrapper_class(result.get("hyperparams", {}))
    if wrapper is not None:
        env = wrapper(env)
    if needs_mask_observation(env):  # a config.yml that does not list it
        env = ActionMaskObservation(env)
    return env


def run_day(env: Any, day: int, act: Any) -> tuple[list[dict[str, Any]], float]:
    """
    One episode on load profile ``day``.

    :param env: a PowerGym env (``gym.make``'s)
    :param day: the load profile
    :param act: observation -> action (None for ``dss_control``)
    :return: the device state after every hour (:meth:`PowerGymEnv.device_state`) and the episode's return
    """
    obs, _ = env.reset(options={"load_profile": day})
    states, total, done = [], 0.0, False
    while not done:
        obs, reward, terminated, truncated, _ = env.step(act(obs))
        total += reward
        states.append(env.unwrapped.device_state())
        done = terminated or truncated
    return states, total

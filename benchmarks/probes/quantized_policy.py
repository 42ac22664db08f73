"""
Does an integer grid cost a trained continuous policy anything? Its own actions, snapped to the grid.

For a continuous run of a ``benchmarks.compare`` results folder (``--algo sac``, ``tqc`` or ``crossq``; its final
checkpoint), the deterministic policy plays ``--episodes`` evaluation episodes as it is, then the same episodes
(the same reset seeds) with every action dimension snapped to the nearest point of an ``n``-point grid of its
bounds, for each ``n`` of ``--n-bins`` (the grid of ``intsac-d<n>``: ``low + (high - low) * a / (n - 1)``,
``a = 0, ..., n - 1``). A policy that keeps its return on the grid shows that the grid can hold what the continuous
learner found, so that an integer learner's shortfall there lies in its learning, not in its actions.

Prints a table (per setting: the mean and standard deviation of the episode returns, the mean episode length,
the fraction of the episodes that reached the time limit, and the mean and largest distance of an action from its
snapped value, in units of the grid's step) and writes it as JSON (``--out``).

    python -m benchmarks.probes.quantized_policy --results docs/benchmarks/bullet-1e5-ent0.1 --env HopperBulletEnv-v0 \\
        --algo sac --seed 0 --n-bins 17 9 5 --out docs/benchmarks/bullet-1e5-ent0.1/quantized-sac-seed0.json
"""

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.runner.results import write_text_atomic
from benchmarks.runner.trained import add_run_arguments, chosen_policy, evaluation_env
from sb3_intsac.common import IntegerActionsMixin


def snap_to_grid(action: np.ndarray, low: np.ndarray, high: np.ndarray, n: int) -> np.ndarray:
    """
    The nearest point of the ``n``-point grid of ``[low, high]`` (both ends included) per dimension.

    :param action: actions, shape ``(..., K)``, within the bounds (a value outside is clipped to them first)
    :param low: the lower bounds, shape ``(K,)``, finite
    :param high: the upper bounds, shape ``(K,)``, finite and above ``low``
    :param n: points per dimension, >= 2
    :return: the snapped actions, the same shape and dtype
    :raise ValueError: ``n`` < 2 or bounds that are not finite
    """
    if n < 2:
        raise ValueError(f"a grid needs n >= 2 points, got {n}")
    if not (np.all(np.isfinite(low)) and np.all(np.isfinite(high))):
        raise ValueError(f"the action space has infinite bounds ({low}, {high}): it has no grid")
    step = (high - low) / (n - 1)
    index = np.rint((np.clip(action, low, high) - low) / step)
    return (low + index * step).astype(np.asarray(action).dtype)


def play(env: Any, act: Any, episodes: int, first_seed: int) -> list[dict[str, Any]]:
    """
    ``episodes`` episodes of ``act`` (observation to action), reset with seeds ``first_seed, first_seed + 1, ...``.

    :return: per episode: ``return``, ``length``, ``time_limit`` (it ended by truncation, not in a terminal state)
    """
    played = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=first_seed + episode)
        total, length, terminated, truncated = 0.0, 0, False, False
        while not (terminated or truncated):
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += float(reward)
            length += 1
        played.append({"return": total, "length": length, "time_limit": bool(truncated and not terminated)})
    return played


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.probes.quantized_policy``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.probes.quantized_policy",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_run_arguments(parser)
    parser.set_defaults(algo="sac")
    parser.add_argument(
        "--n-bins",
        type=int,
        nargs="+",
        default=[17, 9],
        help="the grids to snap to, points per dimension (default: %(default)s)",
    )
    parser.add_argument("--episodes", type=int, default=10, help="episodes per setting (default: %(default)s)")
    parser.add_argument(
        "--env-seed",
        type=int,
        default=1000,
        help="the reset seed of the first episode, then +1 per episode (default: %(default)s)",
    )
    parser.add_argument("--out", type=Path, help="JSON file of the numbers (default: print only)")
    args = parser.parse_args(argv)
    if min(args.n_bins) < 2 or args.episodes < 1:
        parser.error("--n-bins needs grids of at least 2 points and --episodes at least 1")

    result, model, statistics = chosen_policy(args)
    if isinstance(model, IntegerActionsMixin):
        print(f"error: {args.algo} acts on an integer grid already; give a continuous run (sac, tqc, crossq)", file=sys.stderr)
        sys.exit(2)
    env = evaluation_env(result)
    low, high = env.action_space.low, env.action_space.high

    def policy(obs: np.ndarray) -> np.ndarray:
        if statistics is not None:
            obs = statistics.normalize_obs(obs)
        return model.predict(obs, deterministic=True)[0]

    settings: list[dict[str, Any]] = []
    for n in [None, *args.n_bins]:
        distances: list[np.ndarray] = []

        def act(obs: np.ndarray, n: int | None = n, distances: list[np.ndarray] = distances) -> np.ndarray:
            action = policy(obs)
            if n is None:
                return action
            snapped = snap_to_grid(action, low, high, n)
            distances.append(np.abs(np.clip(action, low, high) - snapped) / ((high - low) / (n - 1)))
            return snapped

        played = play(env, act, args.episodes, args.env_seed)
        returns = np.array([episode["return"] for episode in played])
        moved = np.concatenate(distances) if distances else np.zeros(1)
        settings.append(
            dict(
                n_bins=n,
                mean_return=float(returns.mean()),
                std_return=float(returns.std()),
                mean_length=float(np.mean([episode["length"] for episode in played])),
                time_limits=float(np.mean([episode["time_limit"] for episode in played])),
                mean_distance=float(moved.mean()),
                largest_distance=float(moved.max()),
                episodes=played,
            )
        )
    env.close()
    run = result["run"]
    print(
        f"{args.env} {args.algo} seed {run['seed']} ({result['curve'][-1]['timesteps']} steps), {args.episodes} "
        f"episodes from reset seed {args.env_seed}, deterministic actions:"
    )
    print("| actions | mean return | std | mean length | at the time limit | distance to the grid (steps): mean | largest |")
    print("|---|---|---|---|---|---|---|")
    for row in settings:
        name = "continuous" if row["n_bins"] is None else f"snapped to {row['n_bins']} points"
        print(
            f"| {name} | {row['mean_return']:.1f} | {row['std_return']:.1f} | {row['mean_length']:.0f} | "
            f"{row['time_limits']:.0%} | {row['mean_distance']:.2f} | {row['largest_distance']:.2f} |"
        )
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        numbers = dict(
            env=args.env,
            algo=args.algo,
            seed=run["seed"],
            timesteps=result["curve"][-1]["timesteps"],
            env_seed=args.env_seed,
            settings=settings,
        )
        write_text_atomic(args.out, json.dumps(numbers, indent=1) + "\n")


if __name__ == "__main__":
    main()

"""
One test day of a trained PowerGym policy next to OpenDSS's own controllers: what each does, hour by hour.

For a run of a ``benchmarks.compare`` results folder (by default the seed of ``--algo`` with the best final
return), the policy of its final checkpoint (``benchmarks._checkpoint``) controls the feeder for one test day
(deterministic actions, or sampled ones with ``--stochastic``: the policy as it acts in training), in the run's
own env settings (a run with ``--env-kwargs max_tap_change=2`` keeps its tap-rate limit, and a masked model is
given the env's masks, as in its evaluations); the same day is then run with OpenDSS's RegControls/CapControls
(``dss_control=True``, which acts by its own rules and ignores a tap-rate limit).
The figure has, per hour: the tap position of every regulator, the state of every capacitor, the battery
power (the controllers leave the batteries idle), and the band of node voltages (lowest and highest per-unit
voltage of any node) with the 0.95-1.05 limits. A CSV beside it holds the same numbers.

    python -m benchmarks.policy_day --results docs/benchmarks/powergym-1e5 --env PowerGym-13Bus-v0 \\
        --out docs/benchmarks/powergym-1e5/13Bus_day.png
"""

import argparse
import csv
import json
import pickle
import sys
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks import _checkpoint
from benchmarks._algos import parse_algo
from benchmarks._results import atomic_path, read_results
from benchmarks.compare import checkpoint_spec

V_LOW, V_HIGH = 0.95, 1.05


def best_run(results_dir: Path, env_id: str, algo: str, seed: int | None = None) -> dict[str, Any]:
    """
    The result of ``algo`` on ``env_id`` with the best final return (or the one of ``seed``).

    :raise ValueError: no such finished run in the folder
    """
    results, _ = read_results(results_dir)
    found = [r for r in results if r["run"]["env"] == env_id and r["run"]["algo"] == algo
             and (seed is None or r["run"]["seed"] == seed)]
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
    parser.add_argument("--checkpoint-dir", type=Path, default=_checkpoint.default_checkpoint_dir(),
                        help="where the runs' checkpoints are (benchmarks.compare's --checkpoint-dir)")


def final_checkpoint(result: dict[str, Any], checkpoint_dir: Path) -> tuple["_checkpoint.Checkpoint", Any]:
    """
    A run's final checkpoint, and its model (the run's algorithm, integer or continuous, on the CPU).

    :raise ValueError: the run has no usable final checkpoint (made before checkpoints, or deleted)
    """
    from rl_zoo3.utils import ALGOS

    from sb3_intsac import zoo

    zoo.register_algorithm()  # rl_zoo3's algorithms, with the integer ones
    run = result["run"]
    run_dir = _checkpoint.run_checkpoint_dir(checkpoint_dir, checkpoint_spec(run))
    found = _checkpoint.latest(run_dir, checkpoint_spec(run), run["timesteps"], log=print)
    if found is None or found.num_timesteps < result["curve"][-1]["timesteps"]:
        raise ValueError(f"no final checkpoint of {run['env']} {run['algo']} seed {run['seed']} in {run_dir} "
                         "(re-run its benchmarks.compare command with checkpoints to make one)")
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
    from sb3_intsac import zoo

    zoo.import_env_packages()
    try:
        result = best_run(args.results, args.env, args.algo, args.seed)
        model, statistics = load_policy(result, args.checkpoint_dir)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    return result, model, statistics


def checkpoint_statistics(found: "_checkpoint.Checkpoint") -> Any:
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
    import gymnasium as gym
    from rl_zoo3.utils import get_wrapper_class

    from sb3_intsac.masks import ActionMaskObservation, needs_mask_observation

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


def plot_day(policy: list[dict[str, Any]], controllers: list[dict[str, Any]], path: Path, title: str) -> None:
    """The figure of the module docstring (PNG), written to a temporary file, then renamed."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    hours = np.arange(1, len(policy) + 1)
    first = policy[0]
    panels = [("regulator tap (0..32)", "taps", first["regulator_names"]),
              ("capacitor", "capacitors", first["capacitor_names"]),
              ("battery power kW (+ discharge)", "battery_kw", first["battery_names"])]
    panels = [panel for panel in panels if panel[2]]
    figure, axes = plt.subplots(len(panels) + 1, 1, figsize=(8, 2.3 * (len(panels) + 1)), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for axis, (ylabel, key, names) in zip(axes, panels):
        for k, name in enumerate(names):
            colour = colours[k % len(colours)]
            offset = 0.04 * k if key == "capacitors" else 0.0  # capacitors side by side, not on top of each other
            axis.step(hours, [s[key][k] + offset for s in policy], where="mid", color=colour,
                      label=f"{name.split('.', 1)[-1]} (policy)")
            if key != "battery_kw":  # OpenDSS's controllers leave the batteries idle
                axis.step(hours, [s[key][k] + offset for s in controllers], where="mid", color=colour,
                          linestyle="--", alpha=0.8, label=f"{name.split('.', 1)[-1]} (OpenDSS)")
        if key == "capacitors":  # both states on the axis, also when every capacitor stays in one all day
            axis.set_yticks([0, 1], ["open", "closed"])
            axis.set_ylim(-0.15, 1.15 + 0.04 * (len(names) - 1))
        axis.set_ylabel(ylabel)
        axis.grid(alpha=0.3)
        axis.legend(fontsize=6, ncol=4, loc="best")
    voltage_axis = axes[-1]
    for states, name, colour in ((policy, "policy", "tab:green"), (controllers, "OpenDSS", "black")):
        low = [s["voltages"].min() for s in states]
        high = [s["voltages"].max() for s in states]
        voltage_axis.fill_between(hours, low, high, step="mid", alpha=0.25, color=colour, label=f"{name}: min-max")
        voltage_axis.step(hours, low, where="mid", color=colour, linewidth=0.8)
        voltage_axis.step(hours, high, where="mid", color=colour, linewidth=0.8)
    for limit in (V_LOW, V_HIGH):
        voltage_axis.axhline(limit, color="tab:red", linestyle=":", linewidth=1)
    voltage_axis.set_ylabel("node voltage (p.u.)")
    voltage_axis.set_xlabel("hour")
    voltage_axis.grid(alpha=0.3)
    voltage_axis.legend(fontsize=7)
    figure.suptitle(title, fontsize=9)
    figure.tight_layout()
    with atomic_path(path) as temporary:
        figure.savefig(temporary, dpi=110, format="png")
    plt.close(figure)


def write_csv(policy: list[dict[str, Any]], controllers: list[dict[str, Any]], path: Path) -> None:
    """One row per (controller, hour): taps, capacitors, battery kW, lowest and highest node voltage."""
    first = policy[0]
    columns = ([f"tap {n}" for n in first["regulator_names"]] + [f"capacitor {n}" for n in first["capacitor_names"]]
               + [f"battery kW {n}" for n in first["battery_names"]] + ["v min", "v max"])
    with atomic_path(path) as temporary, open(temporary, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["controller", "hour", *columns])
        for name, states in (("policy", policy), ("opendss", controllers)):
            for s in states:
                writer.writerow([name, s["hour"], *s["taps"].tolist(), *s["capacitors"].tolist(),
                                 *[f"{v:.3f}" for v in s["battery_kw"]], f"{s['voltages'].min():.5f}",
                                 f"{s['voltages'].max():.5f}"])


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.policy_day``."""
    parser = argparse.ArgumentParser(prog="python -m benchmarks.policy_day", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    add_run_arguments(parser)
    parser.add_argument("--day", type=int, help="the load profile (default: the first test day)")
    parser.add_argument("--stochastic", action="store_true",
                        help="sample the policy's actions (seeded by --seed's run) instead of taking its argmax")
    parser.add_argument("--out", type=Path, help="the PNG (default <results>/<env>/<algo>/day_<day>.png); a CSV "
                                                 "of the same name goes beside it")
    args = parser.parse_args(argv)
    from sb3_intsac.envs.powergym.env import profile_split

    result, model, statistics = chosen_policy(args)
    env = evaluation_env(result)  # the observation the model was trained and evaluated on
    day = args.day if args.day is not None else int(profile_split(env.unwrapped.num_profiles, "test")[0])
    model.set_random_seed(result["run"]["seed"])

    def act(obs: Any) -> np.ndarray:
        if statistics is not None:
            obs = statistics.normalize_obs(obs)
        return model.predict(obs, deterministic=not args.stochastic)[0]

    policy, policy_return = run_day(env, day, act)
    env.close()
    controlled = evaluation_env(result, dss_control=True)
    controllers, controllers_return = run_day(controlled, day, lambda obs: None)
    controlled.close()
    run = result["run"]
    out = args.out or args.results / args.env / args.algo / f"day_{day}.png"
    settings = "".join(f", {key}={value}" for key, value in run.get("env_kwargs", {}).items())
    title = (f"{args.env}{settings}, load profile {day}: {args.algo} seed {run['seed']} ({run['timesteps']} steps"
             f"{', sampled actions' if args.stochastic else ''}) return {policy_return:.2f}, OpenDSS controllers "
             f"{controllers_return:.2f}")
    plot_day(policy, controllers, out, title)
    write_csv(policy, controllers, out.with_suffix(".csv"))
    print(json.dumps(dict(figure=str(out), day=day, policy_return=policy_return,
                          opendss_return=controllers_return, seed=run["seed"], stochastic=args.stochastic)))


if __name__ == "__main__":
    main()

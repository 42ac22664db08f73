"""
One test day of a trained PowerGym policy next to OpenDSS's own controllers: what each does, hour by hour.

For a run of a ``benchmarks.compare`` results folder (by default the seed of ``--algo`` with the best final
return), the policy of its final checkpoint (``benchmarks.runner.checkpoint``) controls the feeder for one test day
(deterministic actions, or sampled ones with ``--stochastic``: the policy as it acts in training), in the run's
own env settings (a run with ``--env-kwargs max_tap_change=2`` keeps its tap-rate limit, and a masked model is
given the env's masks, as in its evaluations); the same day is then run with OpenDSS's RegControls/CapControls
(``dss_control=True``, which acts by its own rules and ignores a tap-rate limit).
The figure has, per hour: the tap position of every regulator, the state of every capacitor, the battery
power (the controllers leave the batteries idle), and the band of node voltages (lowest and highest per-unit
voltage of any node) with the 0.95-1.05 limits. A CSV beside it holds the same numbers.

    python -m benchmarks.probes.policy_day --results docs/benchmarks/powergym-1e5 --env PowerGym-13Bus-v0 \\
        --out docs/benchmarks/powergym-1e5/13Bus_day.png
"""

import argparse
import csv
import json
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.runner.results import atomic_path
from benchmarks.runner.trained import add_run_arguments, chosen_policy, evaluation_env, run_day
from sb3_intsac.envs.powergym.env import V_HIGH, V_LOW, profile_split


def plot_day(policy: list[dict[str, Any]], controllers: list[dict[str, Any]], path: Path, title: str) -> None:
    """The figure of the module docstring (PNG), written to a temporary file, then renamed."""
    import matplotlib  # lazy: matplotlib comes with the extra extra

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: matplotlib comes with the extra extra

    hours = np.arange(1, len(policy) + 1)
    first = policy[0]
    panels = [
        ("regulator tap (0..32)", "taps", first["regulator_names"]),
        ("capacitor", "capacitors", first["capacitor_names"]),
        ("battery power kW (+ discharge)", "battery_kw", first["battery_names"]),
    ]
    panels = [panel for panel in panels if panel[2]]
    figure, axes = plt.subplots(len(panels) + 1, 1, figsize=(8, 2.3 * (len(panels) + 1)), sharex=True)
    colours = plt.rcParams["axes.prop_cycle"].by_key()["color"]
    for axis, (ylabel, key, names) in zip(axes, panels):
        for k, name in enumerate(names):
            colour = colours[k % len(colours)]
            offset = 0.04 * k if key == "capacitors" else 0.0  # capacitors side by side, not on top of each other
            axis.step(
                hours,
                [s[key][k] + offset for s in policy],
                where="mid",
                color=colour,
                label=f"{name.split('.', 1)[-1]} (policy)",
            )
            if key != "battery_kw":  # OpenDSS's controllers leave the batteries idle
                axis.step(
                    hours,
                    [s[key][k] + offset for s in controllers],
                    where="mid",
                    color=colour,
                    linestyle="--",
                    alpha=0.8,
                    label=f"{name.split('.', 1)[-1]} (OpenDSS)",
                )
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
    columns = (
        [f"tap {n}" for n in first["regulator_names"]]
        + [f"capacitor {n}" for n in first["capacitor_names"]]
        + [f"battery kW {n}" for n in first["battery_names"]]
        + ["v min", "v max"]
    )
    with atomic_path(path) as temporary, open(temporary, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["controller", "hour", *columns])
        for name, states in (("policy", policy), ("opendss", controllers)):
            for s in states:
                writer.writerow(
                    [
                        name,
                        s["hour"],
                        *s["taps"].tolist(),
                        *s["capacitors"].tolist(),
                        *[f"{v:.3f}" for v in s["battery_kw"]],
                        f"{s['voltages'].min():.5f}",
                        f"{s['voltages'].max():.5f}",
                    ]
                )


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.probes.policy_day``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.probes.policy_day",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_run_arguments(parser)
    parser.add_argument("--day", type=int, help="the load profile (default: the first test day)")
    parser.add_argument(
        "--stochastic",
        action="store_true",
        help="sample the policy's actions (seeded by --seed's run) instead of taking its argmax",
    )
    parser.add_argument(
        "--out",
        type=Path,
        help="the PNG (default <results>/<env>/<algo>/day_<day>.png); a CSV of the same name goes beside it",
    )
    args = parser.parse_args(argv)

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
    title = (
        f"{args.env}{settings}, load profile {day}: {args.algo} seed {run['seed']} ({run['timesteps']} steps"
        f"{', sampled actions' if args.stochastic else ''}) return {policy_return:.2f}, OpenDSS controllers "
        f"{controllers_return:.2f}"
    )
    plot_day(policy, controllers, out, title)
    write_csv(policy, controllers, out.with_suffix(".csv"))
    print(
        json.dumps(
            dict(
                figure=str(out),
                day=day,
                policy_return=policy_return,
                opendss_return=controllers_return,
                seed=run["seed"],
                stochastic=args.stochastic,
            )
        )
    )


if __name__ == "__main__":
    main()

"""What a step of integer SAC costs on each PowerGym feeder, with its full observation: env steps and gradient steps,
timed in one process in alternating rounds, and what a run of 1e5 steps at one gradient step per env step would take;
with every node's voltage (upstream's observation) and with the devices' observation (``observation="devices"``,
docs/powergym.md).

The feeders' observations differ in width (13Bus 48 numbers, 8500Node 8573), and so does the first layer of every
network; the question is which budget fits (docs/benchmarks/powergym.md, 8500Node). Each round times, for every feeder in
turn and each observation, ``--gradient-steps`` bare ``train()`` updates and ``--env-steps`` env steps of a uniform
random policy (the env alone); the table gives the medians over rounds, and ratios to the first row::

    python -m benchmarks.probes.feeder_cost --out docs/benchmarks/feeder_cost.json

Same networks for every feeder (SB3's SAC default, [256, 256]), batch 256, one PyTorch thread.
"""

import argparse
import json
import time
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch as th

import sb3_intsac.envs.powergym  # noqa: F401  (registers the ids)
from benchmarks.runner.results import write_text_atomic
from sb3_intsac import IntegerSAC
from sb3_intsac.envs.powergym.env import OBSERVATIONS

FEEDERS = ("13Bus", "34Bus", "123Bus", "8500Node")


def make(system: str, observation: str = "nodes") -> gym.Env:
    """The feeder's env (8500Node with its one-profile substitute load shape, as the benchmarks run it)."""
    kwargs = dict(substitute_load_shape=True) if system == "8500Node" else {}
    return gym.make(f"PowerGym-{system}-v0", observation=observation, **kwargs)


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--feeders", nargs="+", default=list(FEEDERS), choices=FEEDERS)
    parser.add_argument("--rounds", type=int, default=3)
    parser.add_argument("--gradient-steps", type=int, default=20, help="updates per feeder per round")
    parser.add_argument("--env-steps", type=int, default=48, help="env steps per feeder per round")
    parser.add_argument(
        "--observations",
        nargs="+",
        default=list(OBSERVATIONS),
        choices=OBSERVATIONS,
        help="the env's observation setting(s) to time (default: both)",
    )
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--out", type=Path, help="JSON file to write (the table goes beside it, .md)")
    args = parser.parse_args(argv)
    if min(args.rounds, args.gradient_steps, args.env_steps) < 1:
        parser.error("--rounds, --gradient-steps and --env-steps must be at least 1")
    th.set_num_threads(1)
    models, envs = {}, {}
    keys = [(system, observation) for system in args.feeders for observation in args.observations]
    for key in keys:
        envs[key] = make(*key)
        envs[key].reset(seed=0)
        models[key] = IntegerSAC(
            "MlpPolicy",
            make(*key),
            buffer_size=4 * args.batch_size,
            seed=0,
            batch_size=args.batch_size,
            learning_starts=args.batch_size,
        )
        models[key].learn(args.batch_size + 1)  # fills the buffer past learning_starts: one update
        print(f"{key[0]} ({key[1]}): observation {envs[key].observation_space.shape[0]} numbers, ready", flush=True)
    gradient: dict[tuple[str, str], list[float]] = {key: [] for key in keys}
    stepping: dict[tuple[str, str], list[float]] = {key: [] for key in keys}
    for round_ in range(args.rounds):
        for key in keys:
            start = time.perf_counter()
            models[key].train(gradient_steps=args.gradient_steps, batch_size=args.batch_size)
            gradient[key].append((time.perf_counter() - start) / args.gradient_steps)
            env = envs[key]
            start = time.perf_counter()
            for _ in range(args.env_steps):
                _, _, terminated, truncated, _ = env.step(env.action_space.sample())
                if terminated or truncated:
                    env.reset()
            stepping[key].append((time.perf_counter() - start) / args.env_steps)
        print(f"round {round_ + 1}/{args.rounds} done", flush=True)
    first = keys[0]
    rows = []
    for key in keys:
        grad_s, env_s = float(np.median(gradient[key])), float(np.median(stepping[key]))
        rows.append(
            dict(
                feeder=key[0],
                observation_kind=key[1],
                observation=int(envs[key].observation_space.shape[0]),
                actor_params=sum(p.numel() for p in models[key].actor.parameters()),
                gradient_step_ms=grad_s * 1e3,
                env_step_ms=env_s * 1e3,
                gradient_vs_first=grad_s / float(np.median(gradient[first])),
                run_1e5_hours=1e5 * (grad_s + env_s) / 3600,
            )
        )
    lines = [
        f"| feeder | observation | numbers | actor params | gradient step (ms) | vs {first[0]} ({first[1]}) | "
        "env step (ms) | 1e5 steps at UTD 1 (h) |",
        "|---" * 8 + "|",
    ]
    lines += [
        f"| {r['feeder']} | {r['observation_kind']} | {r['observation']} | {r['actor_params']} | "
        f"{r['gradient_step_ms']:.1f} | {r['gradient_vs_first']:.1f} | {r['env_step_ms']:.2f} | "
        f"{r['run_1e5_hours']:.2f} |"
        for r in rows
    ]
    text = (
        f"Integer SAC, [256, 256], batch {args.batch_size}, one PyTorch thread; medians over {args.rounds} rounds "
        f"of {args.gradient_steps} updates and {args.env_steps} env steps per feeder and observation (`python -m "
        "benchmarks.probes.feeder_cost`); the last column: 1e5 x (gradient step + env step), the learner's own "
        "collection cost left out.\n\n" + "\n".join(lines) + "\n"
    )
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.out, json.dumps(dict(config={**vars(args), "out": str(args.out)}, rows=rows), indent=1) + "\n")
        write_text_atomic(args.out.with_suffix(".md"), text)


if __name__ == "__main__":
    main()

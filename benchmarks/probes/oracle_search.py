"""What the PowerGym oracle's search settings buy: the day's return of each setting against OpenDSS's controllers
and uniform random actions, on the same test days, with the time each search took.

The oracle (:mod:`sb3_intsac.envs.powergym.oracle`) is the upper reference of the PowerGym benchmark; this probe is
the evidence for its defaults (a lookahead of 6 hours, the regulators' common shift)::

    python -m benchmarks.probes.oracle_search --system 13Bus --days 3 --out docs/benchmarks/oracle/search-13bus.json

prints a markdown table (one row per day and controller) and writes it beside the JSON (``.md``).
"""

import argparse
import json
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.runner.results import write_text_atomic
from sb3_intsac.envs.powergym import PowerGymEnv
from sb3_intsac.envs.powergym.oracle import GreedyOracle

#: (label, lookahead, common shift) of the searches compared
SETTINGS = (
    ("one-step", 1, True),
    ("lookahead 6, one device at a time", 6, False),
    ("lookahead 6 (default)", 6, True),
    ("lookahead 24", 24, True),
)


def day_return(env: PowerGymEnv, day: int, act) -> float:
    """The return of one day (``load_profile=day``) with ``act()`` choosing each hour's action."""
    env.reset(options=dict(load_profile=day))
    total, done = 0.0, False
    while not done:
        _, reward, terminated, truncated, _ = env.step(act())
        total, done = total + float(reward), terminated or truncated
    return total


def measure(system: str, days: list[int]) -> list[dict[str, Any]]:
    """One row per (day, controller): ``day``, ``controller``, ``return``, ``seconds``."""
    env = PowerGymEnv(system, load_profiles="test")
    dss = PowerGymEnv(system, load_profiles="test", dss_control=True)
    rows = []
    for day in days:
        rng = np.random.default_rng(day)
        controllers = [("dss", dss, lambda: None), ("random", env, lambda rng=rng: rng.integers(env.nvec))]
        controllers += [
            (name, env, GreedyOracle(env, lookahead=lookahead, common_shift=shift).act) for name, lookahead, shift in SETTINGS
        ]
        for name, on, act in controllers:
            start = time.perf_counter()
            value = day_return(on, day, act)
            rows.append(dict(day=day, controller=name, **{"return": value}, seconds=time.perf_counter() - start))
            print(f"  day {day}, {name}: {value:.3f} ({rows[-1]['seconds']:.0f} s)", flush=True)
    return rows


def table(rows: list[dict[str, Any]]) -> str:
    """The markdown table of :func:`measure`'s rows, with the mean over the days per controller."""
    days = sorted({r["day"] for r in rows})
    lines = [
        "| controller | " + " | ".join(f"day {d}" for d in days) + " | mean | seconds a day |",
        "|---" * (len(days) + 3) + "|",
    ]
    for name in dict.fromkeys(r["controller"] for r in rows):
        own = [r for r in rows if r["controller"] == name]
        lines.append(
            f"| {name} | "
            + " | ".join(f"{r['return']:.3f}" for r in own)
            + f" | {np.mean([r['return'] for r in own]):.3f} | {np.mean([r['seconds'] for r in own]):.1f} |"
        )
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--system", default="13Bus", choices=["13Bus", "34Bus", "123Bus", "8500Node"])
    parser.add_argument("--days", type=int, default=3, help="the first N test days")
    parser.add_argument("--out", type=Path, help="JSON file to write (the table goes beside it, .md)")
    args = parser.parse_args(argv)
    if args.days < 1:
        parser.error("--days must be at least 1")
    pool = PowerGymEnv(args.system, load_profiles="test").profile_pool
    days = [int(d) for d in pool[: args.days]]
    rows = measure(args.system, days)
    text = (
        f"### The oracle's search on {args.system}: the day's return per setting\n\n"
        f"`python -m benchmarks.probes.oracle_search --system {args.system} --days {args.days}`; seconds: wall-clock "
        "of one day's search on this machine.\n\n" + table(rows)
    )
    print(text)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.out, json.dumps(dict(system=args.system, days=days, rows=rows), indent=1) + "\n")
        write_text_atomic(args.out.with_suffix(".md"), text)


if __name__ == "__main__":
    main()

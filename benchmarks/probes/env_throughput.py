"""Throughput of the PowerGym envs: env steps/s, reset ms and the bare OpenDSS solve, beside upstream's record.

Measured the way upstream's own numbers were measured (docs/powergym.md, Speed). The "upstream rec." columns are
not measured in this run: they are :data:`UPSTREAM`, a record of upstream PowerGym measured once on another day on
a 2-core VM of the same kind, so their ratio "x rec." carries the difference between two machines and two days.

- reset: median of 20 resets (8500Node: 5);
- steps/s: 24 / wall time of 24 random steps (reset excluded), median over 10 episodes (8500Node: 3);
- solve: median of ``Solution.Solve()`` right after random device changes (96 calls; 8500Node: 24),
  the power flow an env step has to pay; the floor under any implementation on this engine;
- CPU steps/s: the same episodes timed with this process's CPU time, which stays meaningful when
  other processes share the cores (wall-clock numbers then drop, this one does not).

Usage::

    python benchmarks/probes/env_throughput.py [--systems 13Bus 34Bus] [--data-dir DIR] [--markdown]
"""

from __future__ import annotations

import argparse
import statistics
import time

import numpy as np

from sb3_intsac.envs.powergym import PowerGymEnv
from sb3_intsac.envs.powergym.circuit import REG_MAX_TAP, REG_MIN_TAP, REG_NUM_TAPS

#: a record, not a measurement of this run: upstream PowerGym (commit c9fc6d8) timed once by this method on another
#: day, on a 2-core VM of this project's kind (docs/powergym.md, Speed): steps/s, reset ms, solve-after-changes ms
UPSTREAM = {
    "13Bus": (1192, 21.9, 0.11),
    "34Bus": (720, 59.7, 0.29),
    "123Bus": (346, 78.7, 0.52),
    "8500Node": (12.0, 1096, 15.89),
}
BIG = {"8500Node"}


def measure(system: str, data_dir=None, seed: int = 0) -> dict:
    t0 = time.perf_counter()
    env = PowerGymEnv(system, data_dir=data_dir, substitute_load_shape=True, load_profiles="all")
    make_s = time.perf_counter() - t0
    rng = np.random.default_rng(seed)
    big = system in BIG
    env.reset(seed=seed)  # warm-up

    resets = []
    for _ in range(5 if big else 20):
        t = time.perf_counter()
        env.reset()
        resets.append(time.perf_counter() - t)

    rates, cpu_rates = [], []
    for _ in range(3 if big else 10):
        env.reset()
        actions = rng.integers(0, env.nvec, size=(24, len(env.nvec)))
        t, cpu = time.perf_counter(), time.process_time()
        for a in actions:
            env.step(a)
        rates.append(24 / (time.perf_counter() - t))
        cpu_rates.append(24 / max(time.process_time() - cpu, 1e-9))

    env.reset()
    c = env.circuit
    solves = []
    for _ in range(24 if big else 96):
        taps = rng.integers(0, REG_NUM_TAPS + 1, env.n_reg)
        c.set_capacitors(rng.integers(0, 2, env.n_cap))
        c.set_regulators(taps, taps * ((REG_MAX_TAP - REG_MIN_TAP) / REG_NUM_TAPS) + REG_MIN_TAP)
        kw = rng.uniform(-1, 1, env.n_bat) * env.bat_max_kw
        c.set_generators(kw, kw / env.bat_pf)
        t = time.perf_counter()
        c.solve()
        solves.append(time.perf_counter() - t)
    return {
        "system": system,
        "make_s": make_s,
        "reset_ms": 1e3 * statistics.median(resets),
        "steps_per_s": statistics.median(rates),
        "cpu_steps_per_s": statistics.median(cpu_rates),
        "solve_ms": 1e3 * statistics.median(solves),
    }


def main(argv=None) -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--systems", nargs="+", default=list(UPSTREAM), choices=list(UPSTREAM))
    parser.add_argument("--data-dir", default=None, help="default: $SB3_INTSAC_POWERGYM_DATA, else the user cache")
    parser.add_argument("--markdown", action="store_true", help="print a Markdown table")
    args = parser.parse_args(argv)

    header = (
        "system",
        "steps/s",
        "upstream rec.",
        "x rec.",
        "CPU steps/s",
        "reset ms",
        "upstream rec.",
        "solve ms",
        "upstream rec. solve",
        "make s",
    )
    rows = []
    for system in args.systems:
        r = measure(system, args.data_dir)
        up_rate, up_reset, up_solve = UPSTREAM[system]
        rows.append(
            (
                system,
                f"{r['steps_per_s']:.0f}",
                f"{up_rate:g}",
                f"{r['steps_per_s'] / up_rate:.1f}",
                f"{r['cpu_steps_per_s']:.0f}",
                f"{r['reset_ms']:.2f}",
                f"{up_reset:g}",
                f"{r['solve_ms']:.3f}",
                f"{up_solve:g}",
                f"{r['make_s']:.2f}",
            )
        )
        if not args.markdown:
            print(
                "  ".join(f"{v:>14}" for v in rows[-1])
                if len(rows) > 1
                else "  ".join(f"{h:>14}" for h in header) + "\n" + "  ".join(f"{v:>14}" for v in rows[-1]),
                flush=True,
            )
    if args.markdown:
        print("| " + " | ".join(header) + " |")
        print("|" + "---|" * len(header))
        for row in rows:
            print("| " + " | ".join(row) + " |")


if __name__ == "__main__":
    main()

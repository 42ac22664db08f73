"""Cost of the integer sampler against SB3's squashed Gaussian: one sample and its log-probability, with and
without the backward pass, at SAC's batch size, alternating rounds in one process.

What the actor's distribution adds to a gradient step (``benchmarks/probes/throughput.py`` times the whole step): SAC calls
it twice per step, once with gradient (the actor's loss) and once without (the target's next actions). Each round
times ``--calls`` calls of every distribution in turn; the table gives the median over rounds of the time per call
and its ratio to the Gaussian's of the same mode::

    python -m benchmarks.probes.sampler_cost --dims 6 --n-bins 9 17 --out docs/benchmarks/sampler_cost.json
"""

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import torch as th
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution

from benchmarks.runner.results import write_text_atomic
from sb3_intsac import IntegerDistribution


def timer(name: str, dims: int, batch: int, grad: bool) -> Callable[[int], float]:
    """A function that times ``calls`` sample + log-probability calls (and their backward pass with ``grad``)."""
    if name == "gaussian":
        dist = SquashedDiagGaussianDistribution(dims)
        params = [th.randn(batch, dims, requires_grad=grad), th.randn(batch, dims, requires_grad=grad)]
    else:
        n_bins = int(name.removeprefix("integer d"))
        dist = IntegerDistribution([n_bins] * dims)  # type: ignore[assignment]
        params = [th.randn(batch, dims * n_bins, requires_grad=grad)]

    def run(calls: int) -> float:
        start = time.perf_counter()
        for _ in range(calls):
            with th.set_grad_enabled(grad):
                actions, log_prob = dist.log_prob_from_params(*params)
                if grad:
                    (actions.sum() + log_prob.sum()).backward()
        return (time.perf_counter() - start) / calls

    return run


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dims", type=int, default=6, help="action dimensions (HalfCheetah: 6)")
    parser.add_argument("--n-bins", type=int, nargs="+", default=[9, 17])
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--calls", type=int, default=200, help="calls per distribution per round")
    parser.add_argument("--out", type=Path, default=None, help="JSON file for the table (and a .md beside it)")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    names = ["gaussian", *(f"integer d{n}" for n in args.n_bins)]
    rows = []
    for grad in (True, False):
        timers = {name: timer(name, args.dims, args.batch_size, grad) for name in names}
        times: dict[str, list[float]] = {name: [] for name in names}
        for _ in range(args.rounds):
            for name, run in timers.items():
                times[name].append(run(args.calls))
        base = float(np.median(times["gaussian"]))
        for name in names:
            median = float(np.median(times[name]))
            rows.append(dict(distribution=name, backward=grad, us_per_call=median * 1e6, ratio=median / base))
    lines = [
        f"{args.dims} dimensions, batch {args.batch_size}, {args.rounds} rounds x {args.calls} calls, 1 torch "
        "thread; median time per call",
        "",
        "| distribution | backward | us per call | vs Gaussian |",
        "|---|---|---|---|",
    ]
    lines += [
        f"| {r['distribution']} | {'yes' if r['backward'] else 'no'} | {r['us_per_call']:.0f} | {r['ratio']:.2f} |"
        for r in rows
    ]
    print("\n".join(lines))
    if args.out is not None:
        write_text_atomic(args.out, json.dumps(dict(config=vars(args) | {"out": str(args.out)}, rows=rows), indent=1))
        write_text_atomic(args.out.with_suffix(".md"), "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

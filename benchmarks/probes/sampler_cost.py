"""Cost of the integer sampler against SB3's squashed Gaussian: one sample and its log-probability, with and
without the backward pass, at SAC's batch size, alternating rounds in one process; and the same with the actor's
last layer in front (``--latent`` features to ``sum(n_k)`` logits, against the Gaussian's two layers to K means and
K log-stds).

What the actor's distribution adds to a gradient step (``benchmarks/probes/throughput.py`` times the whole step): SAC calls
it twice per step, once with gradient (the actor's loss) and once without (the target's next actions). Each round
times ``--calls`` calls of every distribution in turn; the table gives the median over rounds of the time per call,
its ratio to the Gaussian's of the same part and mode, and the extra time per gradient step (one call with the
backward pass and one without, less the Gaussian's)::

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


def timer(name: str, dims: int, batch: int, grad: bool, latent: int | None = None) -> Callable[[int], float]:
    """
    A function that times ``calls`` sample + log-probability calls (and their backward pass with ``grad``).

    With ``latent``, the parameters come from the actor's last layer(s) applied to ``latent`` features (SB3's
    Gaussian actor: one layer for the means, one for the log-stds; the integer actor: one layer to the logits).
    """
    sizes: list[int]
    if name == "gaussian":
        dist = SquashedDiagGaussianDistribution(dims)
        sizes = [dims, dims]
    else:
        n_bins = int(name.removeprefix("integer d"))
        dist = IntegerDistribution([n_bins] * dims)  # type: ignore[assignment]
        sizes = [dims * n_bins]
    if latent is None:
        inputs = [th.randn(batch, size, requires_grad=grad) for size in sizes]
        layers: list[Callable[[th.Tensor], th.Tensor]] = [lambda x: x] * len(sizes)
    else:
        features = th.randn(batch, latent, requires_grad=grad)
        inputs = [features] * len(sizes)
        layers = [th.nn.Linear(latent, size) for size in sizes]

    def run(calls: int) -> float:
        start = time.perf_counter()
        for _ in range(calls):
            with th.set_grad_enabled(grad):
                actions, log_prob = dist.log_prob_from_params(*(layer(x) for layer, x in zip(layers, inputs, strict=True)))
                if grad:
                    (actions.sum() + log_prob.sum()).backward()
        return (time.perf_counter() - start) / calls

    return run


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--dims", type=int, default=6, help="action dimensions (HalfCheetah: 6)")
    parser.add_argument("--n-bins", type=int, nargs="+", default=[9, 17])
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--latent", type=int, default=256, help="features into the actor's last layer (SAC: 256)")
    parser.add_argument("--rounds", type=int, default=9)
    parser.add_argument("--calls", type=int, default=200, help="calls per distribution per round")
    parser.add_argument("--out", type=Path, default=None, help="JSON file for the table (and a .md beside it)")
    args = parser.parse_args(argv)
    th.set_num_threads(1)
    names = ["gaussian", *(f"integer d{n}" for n in args.n_bins)]
    parts = {"sampler": None, "last layer and sampler": args.latent}
    rows = []
    for part, latent in parts.items():
        for grad in (True, False):
            timers = {name: timer(name, args.dims, args.batch_size, grad, latent) for name in names}
            times: dict[str, list[float]] = {name: [] for name in names}
            for _ in range(args.rounds):
                for name, run in timers.items():
                    times[name].append(run(args.calls))
            base = float(np.median(times["gaussian"]))
            for name in names:
                median = float(np.median(times[name]))
                rows.append(dict(part=part, distribution=name, backward=grad, us_per_call=median * 1e6, ratio=median / base))
    us = {(r["part"], r["distribution"], r["backward"]): r["us_per_call"] for r in rows}
    for r in rows:  # one call with the backward pass and one without, less the Gaussian's
        r["extra_us_per_gradient_step"] = sum(
            us[(r["part"], r["distribution"], grad)] - us[(r["part"], "gaussian", grad)] for grad in (True, False)
        )
    lines = [
        f"{args.dims} dimensions, batch {args.batch_size}, last layer from {args.latent} features, {args.rounds} rounds "
        f"x {args.calls} calls, 1 torch thread; median time per call",
        "",
        "| part | distribution | backward | us per call | vs Gaussian | extra us per gradient step |",
        "|---|---|---|---|---|---|",
    ]
    lines += [
        f"| {r['part']} | {r['distribution']} | {'yes' if r['backward'] else 'no'} | {r['us_per_call']:.0f} | "
        f"{r['ratio']:.2f} | {r['extra_us_per_gradient_step']:.0f} |"
        for r in rows
    ]
    print("\n".join(lines))
    if args.out is not None:
        write_text_atomic(args.out, json.dumps(dict(config=vars(args) | {"out": str(args.out)}, rows=rows), indent=1))
        write_text_atomic(args.out.with_suffix(".md"), "\n".join(lines) + "\n")


if __name__ == "__main__":
    main()

"""Cost of integer SAC against continuous SAC: env steps/s and gradient steps/s, in one process, run alternately.

With ``--family sac tqc crossq``, the same for each algorithm of the SAC family: integer TQC against TQC and
integer CrossQ against CrossQ (sb3-contrib), each ratio against its own continuous parent.

Same env, same network sizes (each parent's default: [256, 256]; CrossQ's critics [1024, 1024]), same batch
size, one gradient step per env step.
Each round times, for every model in turn, ``--steps`` env steps of ``learn()`` (collection + updates) and then
``--gradient-steps`` bare ``train()`` updates; alternating rounds spread the machine's noise over all models.
Ratios are against the continuous parent (> 1 means slower). With ``--gumbel-rao-samples R``, integer SAC with the
Gumbel-Rao gradient (R Gumbel draws per straight-through gradient) on each grid is timed too, and its cost is
also given against plain STGS (R = 1) on the same grid.

    python -m benchmarks.probes.throughput --env Pendulum-v1 --out docs/benchmarks/throughput_pendulum.json
    python -m benchmarks.probes.throughput --env Pendulum-v1 --n-bins 17 --gumbel-rao-samples 8 \
        --out docs/benchmarks/throughput_gumbel_rao.json
    python -m benchmarks.probes.throughput --env Pendulum-v1 --family sac tqc crossq --n-bins 17 \
        --out docs/benchmarks/throughput_family.json

With ``--categorical``, integer SAC with every dimension categorical (the critic sees one-hots,
:mod:`sb3_intsac.critics`) on each grid is timed too, and its cost is also given against the ordinal model.
"""

import argparse
import json
import time
from pathlib import Path

import numpy as np
import torch as th

from benchmarks.runner.results import write_text_atomic
from sb3_intsac.family import ALGORITHMS

# parent name -> (continuous class, integer class, the names in the table), from the family's table
FAMILY = {
    spec.parent: (spec.parent_class, spec.algorithm, f"continuous {spec.parent_class.__name__}", spec.label)
    for spec in ALGORITHMS.values()
}


def n_params(module: th.nn.Module) -> int:
    return sum(p.numel() for p in module.parameters())


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--env", default="Pendulum-v1")
    parser.add_argument("--rounds", type=int, default=5)
    parser.add_argument("--steps", type=int, default=500, help="env steps per model per round")
    parser.add_argument("--gradient-steps", type=int, default=500, help="bare updates per model per round")
    parser.add_argument("--batch-size", type=int, default=256)
    parser.add_argument("--threads", type=int, default=1)
    parser.add_argument("--n-bins", type=int, nargs="+", default=[9, 17], help="grids of integer SAC (default 9 17)")
    parser.add_argument(
        "--gumbel-rao-samples",
        type=int,
        nargs="+",
        default=[],
        metavar="R",
        help="also time integer SAC with R Gumbel-Rao samples on each grid",
    )
    parser.add_argument(
        "--categorical",
        action="store_true",
        help="also time each grid with every dimension categorical (one-hot critic input)",
    )
    parser.add_argument(
        "--family",
        nargs="+",
        default=["sac"],
        choices=list(FAMILY),
        help="the continuous parents timed, each with its integer version (default sac)",
    )
    parser.add_argument("--out", type=Path, default=None, help="JSON file for the table")
    args = parser.parse_args()
    th.set_num_threads(args.threads)
    if "Bullet" in args.env:
        import pybullet_envs_gymnasium  # noqa: F401 (lazy: PyBullet is the bullet extra; registers the ids)

    common = dict(batch_size=args.batch_size, learning_starts=args.batch_size, seed=0)
    models, parent_of = {}, {}  # model name -> model, and -> the name of its continuous parent
    stgs_twin = {}  # Gumbel-Rao or categorical model -> the STGS ordinal model of its grid
    for family in args.family:
        continuous, integer, base, integer_name = FAMILY[family]
        models[base] = continuous("MlpPolicy", args.env, **common)
        parent_of[base] = base
        for n_bins in args.n_bins:
            stgs = f"{integer_name} d{n_bins}"
            models[stgs] = integer("MlpPolicy", args.env, policy_kwargs=dict(n_bins=n_bins), **common)
            parent_of[stgs] = base
            for samples in args.gumbel_rao_samples:
                name = f"{stgs}, Gumbel-Rao R={samples}"
                models[name] = integer(
                    "MlpPolicy", args.env, policy_kwargs=dict(n_bins=n_bins, gumbel_rao_samples=samples), **common
                )
                stgs_twin[name], parent_of[name] = stgs, base
            if args.categorical:
                name = f"{stgs}, categorical"
                models[name] = integer("MlpPolicy", args.env, categorical=True, policy_kwargs=dict(n_bins=n_bins), **common)
                stgs_twin[name], parent_of[name] = stgs, base
    env_time = dict.fromkeys(models, 0.0)
    grad_time = dict.fromkeys(models, 0.0)
    for model in models.values():
        model.learn(args.batch_size + 100)  # fill the buffer past learning_starts, warm up
    for round_ in range(args.rounds):
        for name, model in models.items():
            start = time.perf_counter()
            model.learn(args.steps, reset_num_timesteps=False)
            env_time[name] += time.perf_counter() - start
            start = time.perf_counter()
            model.train(gradient_steps=args.gradient_steps, batch_size=args.batch_size)
            grad_time[name] += time.perf_counter() - start
        print(f"round {round_ + 1}/{args.rounds} done", flush=True)

    rows = []
    for name, model in models.items():
        base = parent_of[name]
        rows.append(
            dict(
                model=name,
                parent=base,
                env_steps_per_s=args.rounds * args.steps / env_time[name],
                gradient_steps_per_s=args.rounds * args.gradient_steps / grad_time[name],
                time_ratio_per_env_step=env_time[name] / env_time[base],
                time_ratio_per_gradient_step=grad_time[name] / grad_time[base],
                actor_params=n_params(model.actor),
                critic_params=n_params(model.critic),
            )
        )
        if name in stgs_twin:
            rows[-1]["time_ratio_per_gradient_step_vs_stgs"] = grad_time[name] / grad_time[stgs_twin[name]]
    header = (
        "| model | parent | env steps/s | gradient steps/s | time/env step vs parent | time/gradient step vs parent "
        "| actor params | critic params |"
    )
    lines = [
        f"{args.env}, batch {args.batch_size}, {args.rounds} rounds x ({args.steps} env steps + "
        f"{args.gradient_steps} updates), {args.threads} torch thread(s)",
        "",
        header,
        "|---" * 8 + "|",
    ]
    for r in rows:
        lines.append(
            f"| {r['model']} | {r['parent']} | {r['env_steps_per_s']:.1f} | {r['gradient_steps_per_s']:.1f} | "
            f"{r['time_ratio_per_env_step']:.3f} | {r['time_ratio_per_gradient_step']:.3f} | "
            f"{r['actor_params']} | {r['critic_params']} |"
        )
    for r in rows:
        if r["model"] in stgs_twin:
            lines.append(
                f"\n{r['model']} against {stgs_twin[r['model']]}: time per gradient step "
                f"{r['time_ratio_per_gradient_step_vs_stgs']:.3f}"
            )
    print("\n".join(lines))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.out, json.dumps(dict(config=vars(args) | {"out": str(args.out)}, rows=rows), indent=1))
        write_text_atomic(args.out.with_suffix(".md"), "\n".join(lines) + "\n")


if __name__ == "__main__":
    np.set_printoptions(precision=3)
    main()

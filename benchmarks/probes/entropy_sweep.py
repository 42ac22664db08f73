"""Sweep settings of IntegerSAC on Pendulum-v1: the entropy (fixed temperatures against auto targets), the Gumbel
temperature and the learning rate, on 9- and 17-point grids, with continuous SAC (setting ``sac``) as the baseline.

Each run trains IntegerSAC with Pendulum's rl-zoo SAC settings (learning_rate 1e-3, the rest SB3 defaults, but
hidden layers [64, 64] instead of [256, 256] by default, to fit a 2-core machine) and evaluates every
``--eval-freq`` steps on a separate env, both the deterministic policy (the argmax, what the benchmarks report)
and the stochastic one. One JSON file per run under ``--out`` (written atomically; finished runs are skipped on a
re-run), then a markdown table: the deterministic return per evaluation, the final stochastic return, and the
seeds that end below ``--fallback`` (a run that "falls back"), and the critic's bias: at each evaluation, the
smaller of the two Q estimates of each deterministic episode's first state and action minus the discounted return
(gamma 0.99) that the episode then collected, averaged over episodes (positive: the critic overestimates).

    python -m benchmarks.probes.entropy_sweep --out docs/benchmarks/entropy_sweep
    python -m benchmarks.probes.entropy_sweep --settings sac "auto 0.1" "auto 0.05" "auto 0.25" "auto 0.5" "gumbel 0.5" \
        "gumbel 2" "lr 3e-4" --n-bins 9 17 --seeds 10 --timesteps 5000 --eval-freq 1000 --net-arch 256 256 \
        --out docs/benchmarks/d17_study  # the d17 stability study (docs/benchmarks/d17.md)
"""

import argparse
import itertools
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path

import gymnasium as gym
import numpy as np
import torch
from stable_baselines3 import SAC
from stable_baselines3.common.evaluation import evaluate_policy

from benchmarks.runner.lifetime import exit_with_parent
from benchmarks.runner.results import write_text_atomic
from benchmarks.runner.statistics import bootstrap_ci
from sb3_intsac import IntegerSAC

# "auto" settings start the temperature at SB3's 1.0, as when they were run (IntegerSAC's "auto" now starts lower)
SETTINGS = {
    "sac": dict(),  # continuous SAC with the same settings (learning rate, networks): the baseline; no grid
    "fixed 0.02": dict(ent_coef=0.02),
    "fixed 0.05": dict(ent_coef=0.05),
    "auto 0.05": dict(ent_coef="auto_1.0", target_entropy_fraction=0.05),
    "auto 0.1": dict(ent_coef="auto_1.0", target_entropy_fraction=0.1),
    "auto 0.25": dict(ent_coef="auto_1.0", target_entropy_fraction=0.25),
    "auto 0.5": dict(ent_coef="auto_1.0", target_entropy_fraction=0.5),
    # the default target with a lower start of the temperature (SB3's start is 1.0; IntegerSAC's default: 0.1)
    "auto 0.1, start 0.1": dict(ent_coef="auto_0.1", target_entropy_fraction=0.1),
    "auto 0.1, start 0.01": dict(ent_coef="auto_0.01", target_entropy_fraction=0.1),
    # the default entropy target (auto 0.1) with another Gumbel temperature or learning rate
    "gumbel 0.5": dict(ent_coef="auto_1.0", target_entropy_fraction=0.1, gumbel_temperature=0.5),
    "gumbel 2": dict(ent_coef="auto_1.0", target_entropy_fraction=0.1, gumbel_temperature=2.0),
    "lr 3e-4": dict(ent_coef="auto_1.0", target_entropy_fraction=0.1, learning_rate=3e-4),
}
FALLBACK = -400.0  # Pendulum: a policy that ends below this has not learned to swing up and hold


def run_one(
    setting: str, n_bins: int, seed: int, timesteps: int, eval_freq: int, eval_episodes: int, net_arch: list[int]
) -> dict:
    """Train one configuration and return its learning curve."""
    torch.set_num_threads(1)
    kwargs = {"learning_rate": 1e-3, **SETTINGS[setting]}
    policy_kwargs: dict = dict(net_arch=net_arch)
    if "gumbel_temperature" in kwargs:
        policy_kwargs["gumbel_temperature"] = kwargs.pop("gumbel_temperature")
    if setting == "sac":
        model: SAC = SAC("MlpPolicy", "Pendulum-v1", policy_kwargs=policy_kwargs, seed=seed, **kwargs)
    else:
        policy_kwargs["n_bins"] = n_bins
        model = IntegerSAC("MlpPolicy", "Pendulum-v1", policy_kwargs=policy_kwargs, seed=seed, **kwargs)  # type: ignore[arg-type]
    eval_env = gym.make("Pendulum-v1")
    eval_env.reset(seed=10_000 + seed)
    curve, start = [], time.time()
    while model.num_timesteps < timesteps:
        model.learn(eval_freq, reset_num_timesteps=False)
        mean, std, q_bias = evaluate_with_critic(model, eval_env, eval_episodes)
        stochastic, _ = evaluate_policy(model, eval_env, n_eval_episodes=eval_episodes, deterministic=False)
        curve.append(
            dict(
                timesteps=model.num_timesteps,
                mean=float(mean),
                std=float(std),
                mean_stochastic=float(stochastic),
                q_bias=q_bias,
                wall=time.time() - start,
            )
        )
    return dict(
        setting=setting,
        n_bins=None if setting == "sac" else n_bins,
        seed=seed,
        net_arch=net_arch,
        curve=curve,
        gumbel_temperature=getattr(model.policy, "gumbel_temperature", None),
        learning_rate=model.learning_rate,
        ent_coef_final=float(model.ent_coef_tensor)
        if model.ent_coef_optimizer is None
        else float(model.log_ent_coef.exp().item()),
    )


def evaluate_with_critic(model, env, episodes: int, gamma: float = 0.99) -> tuple[float, float, float]:
    """Deterministic evaluation: mean and std of the return, and the critic's mean bias on each first step.

    The bias is min(Q1, Q2)(s_0, a_0) - sum_t gamma^t r_t over each episode (a_0 the actor's deterministic action,
    in the critic's input space), averaged over ``episodes``.
    """
    returns, biases = [], []
    for _ in range(episodes):
        obs, _ = env.reset()
        with torch.no_grad():
            obs_tensor = model.policy.obs_to_tensor(obs)[0]
            action = model.actor(obs_tensor, deterministic=True)
            q_start = float(torch.min(torch.cat(model.critic(obs_tensor, action), dim=1)))
        total, discounted, discount, done = 0.0, 0.0, 1.0, False
        while not done:
            act, _ = model.predict(obs, deterministic=True)
            obs, reward, terminated, truncated, _ = env.step(act)
            total += float(reward)
            discounted += discount * float(reward)
            discount *= gamma
            done = terminated or truncated
        returns.append(total)
        biases.append(q_start - discounted)
    return float(np.mean(returns)), float(np.std(returns)), float(np.mean(biases))


def run_name(setting: str, n_bins: int, seed: int) -> str:
    """The result file of one run; continuous SAC has no grid."""
    grid = "" if setting == "sac" else f"_d{n_bins}"
    return f"{setting.replace(' ', '_').replace(',', '')}{grid}_s{seed}.json"


def write_atomic(path: Path, data: dict) -> None:
    write_text_atomic(path, json.dumps(data, indent=1))


def table(out: Path) -> str:
    """
    Markdown table: mean +- std over seeds of the return at each evaluation, per setting and n_bins, and for the
    integer settings the final deterministic return minus continuous SAC's (setting ``sac``) with a 95%
    percentile bootstrap interval over seeds, where ``sac`` runs are there.
    """
    runs = [json.loads(p.read_text()) for p in sorted(out.glob("*.json"))]
    sac_finals = np.array([r["curve"][-1]["mean"] for r in runs if r["setting"] == "sac"])
    lines = []
    for n_bins in sorted({r["n_bins"] for r in runs}, key=lambda n: -1 if n is None else n):
        steps = sorted({c["timesteps"] for r in runs if r["n_bins"] == n_bins for c in r["curve"]})
        title = "continuous SAC" if n_bins is None else f"{n_bins} bins"
        lines += [
            f"\n**{title}** (mean +- std over seeds of the deterministic evaluation return; the final "
            f"stochastic return; seeds ending below {FALLBACK:g}; the critic's final bias, Q - discounted "
            "return, mean over seeds)\n",
            "| setting | seeds | "
            + " | ".join(f"{s} steps" for s in steps)
            + " | final, stochastic | fall back | final alpha | final Q bias | final - SAC's [95% CI] |",
            "|---|---|" + "---|" * len(steps) + "---|---|---|---|---|",
        ]
        for setting in SETTINGS:
            group = [r for r in runs if r["n_bins"] == n_bins and r["setting"] == setting]
            if not group:
                continue
            cells = []
            for s in steps:
                values = [c["mean"] for r in group for c in r["curve"] if c["timesteps"] == s]
                cells.append(f"{np.mean(values):.0f} +- {np.std(values):.0f}" if values else "")
            alpha = np.mean([r["ent_coef_final"] for r in group])
            stochastic = [r["curve"][-1].get("mean_stochastic") for r in group]
            stochastic_cell = (
                f"{np.mean(stochastic):.0f} +- {np.std(stochastic):.0f}" if None not in stochastic else "-"
            )  # runs made before it was recorded
            fallbacks = sum(r["curve"][-1]["mean"] < FALLBACK for r in group)
            bias = [r["curve"][-1].get("q_bias") for r in group]
            bias_cell = f"{np.mean(bias):.0f}" if None not in bias else "-"  # runs made before it was recorded
            vs_sac = "-"
            if n_bins is not None and len(sac_finals):
                finals = np.array([r["curve"][-1]["mean"] for r in group])
                difference, low, high = bootstrap_ci(finals, sac_finals, "difference")
                vs_sac = f"{difference:+.0f} [{low:+.0f}, {high:+.0f}]"
            lines.append(
                f"| {setting} | {len(group)} | "
                + " | ".join(cells)
                + f" | {stochastic_cell} | {fallbacks}/{len(group)} | {alpha:.3g} | {bias_cell} | {vs_sac} |"
            )
    return "\n".join(lines)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--out", type=Path, default=Path("docs/benchmarks/entropy_sweep"))
    parser.add_argument("--settings", nargs="+", default=list(SETTINGS), choices=list(SETTINGS))
    parser.add_argument("--n-bins", nargs="+", type=int, default=[9, 17])
    parser.add_argument("--seeds", type=int, default=3)
    parser.add_argument("--timesteps", type=int, default=6000)
    parser.add_argument("--eval-freq", type=int, default=2000)
    parser.add_argument("--eval-episodes", type=int, default=10)
    parser.add_argument("--net-arch", type=int, nargs="+", default=[64, 64], help="actor and critic hidden layers")
    parser.add_argument("--workers", type=int, default=2)
    args = parser.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)

    todo, seen = [], set()
    for setting, n_bins, seed in itertools.product(args.settings, args.n_bins, range(args.seeds)):
        path = args.out / run_name(setting, n_bins, seed)
        if path not in seen and not path.exists():  # continuous SAC: one run per seed, whatever the grids
            seen.add(path)
            todo.append((path, (setting, n_bins, seed, args.timesteps, args.eval_freq, args.eval_episodes, args.net_arch)))
    print(f"{len(todo)} runs to do", flush=True)
    start = time.time()
    with ProcessPoolExecutor(args.workers, initializer=exit_with_parent, initargs=(os.getpid(),)) as pool:
        futures = {pool.submit(run_one, *job): path for path, job in todo}
        for done, future in enumerate(as_completed(futures), 1):
            result = future.result()
            write_atomic(futures[future], result)
            elapsed = time.time() - start
            print(
                f"[{done}/{len(todo)}] {futures[future].name}: final {result['curve'][-1]['mean']:.0f} "
                f"(ETA {elapsed / done * (len(todo) - done):.0f} s)",
                flush=True,
            )
    text = table(args.out)
    write_text_atomic(args.out / "table.md", text + "\n")
    print(text)


if __name__ == "__main__":
    main()

"""SB3's identity tasks (and sb3-contrib's masked one) at SB3's test budgets: integer SAC's start and critic input.

The bar of SB3's ``tests/test_identity.py``: a mean reward of 90 (of 100) over 20 deterministic episodes. Each task
uses the budget and settings of SB3's test for it; each setting is a set of :class:`~sb3_intsac.IntegerSAC`
keyword arguments (``"defaults"``: none, what a user gets). The question is which initial temperature of
``ent_coef="auto"`` and which critic input (ordinal grid value or categorical one-hot,
:mod:`sb3_intsac.critics`) reach the bar, and how often. One JSON file per run under ``--out`` (written
atomically; finished runs are skipped on a re-run), then ``table.md`` there: per task and setting, the mean final
reward over seeds, its range, and how many seeds reach 90::

    python -m benchmarks.probes.identity --out docs/benchmarks/identity
    python -m benchmarks.probes.identity --tasks discrete multidiscrete --settings defaults "start 1, ordinal" \\
        --seeds 3 --out /tmp/identity
"""

import argparse
import json
import os
import time
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np

from benchmarks.runner.lifetime import exit_with_parent
from benchmarks.runner.results import write_atomic, write_text_atomic
from sb3_intsac.spaces import mask_bounds

BAR = 90.0  # SB3's reward_threshold for the identity tasks (of 100: 100 steps of reward 1)
EVAL_EPISODES = 20

# SB3's identity tests: discrete tasks with gamma 0.4 and no warm-up; the Box task with SAC's own test settings
# (gamma 0.95, [64, 64], learning rate 1e-3, 700 steps). The masked task is sb3-contrib's (episodes of 50 steps:
# its bar is 45, 90% of the maximum, as for the others).
DISCRETE = dict(gamma=0.4, learning_starts=0)
TASKS: dict[str, dict[str, Any]] = {
    "discrete": dict(env="IdentityEnv", kwargs=DISCRETE, steps=4000, maximum=100.0),
    "multidiscrete": dict(env="IdentityEnvMultiDiscrete", kwargs=DISCRETE, steps=4000, maximum=100.0),
    "multibinary": dict(env="IdentityEnvMultiBinary", kwargs=DISCRETE, steps=4000, maximum=100.0),
    "box-d9": dict(
        env="IdentityEnvBox",
        n_bins=9,
        steps=700,
        maximum=100.0,
        kwargs=dict(gamma=0.95, learning_rate=1e-3, policy_kwargs=dict(net_arch=[64, 64])),
    ),
    "box-d17": dict(
        env="IdentityEnvBox",
        n_bins=17,
        steps=700,
        maximum=100.0,
        kwargs=dict(gamma=0.95, learning_rate=1e-3, policy_kwargs=dict(net_arch=[64, 64])),
    ),
    "masked": dict(env="InvalidActionEnvDiscrete", kwargs=DISCRETE, steps=3000, maximum=50.0),
    "masked-multidiscrete": dict(env="InvalidActionEnvMultiDiscrete", kwargs=DISCRETE, steps=3000, maximum=50.0),
}
SETTINGS: dict[str, dict[str, Any]] = {
    "defaults": {},
    "start 1, ordinal": dict(ent_coef="auto_1.0", categorical=False),
    "start 1, categorical": dict(ent_coef="auto_1.0", categorical=True),
    "start 0.1, ordinal": dict(ent_coef="auto_0.1", categorical=False),
    "start 0.1, categorical": dict(ent_coef="auto_0.1", categorical=True),
    "start 0.01, ordinal": dict(ent_coef="auto_0.01", categorical=False),
    "start 0.01, categorical": dict(ent_coef="auto_0.01", categorical=True),
}
# The settings each task runs by default: the start of the temperature for every task, ordinal against categorical
# where the integers are unordered choices of more than two (for two integers the one-hot is the grid value again).
# "defaults" is one of them for each task (start 0.1; categorical for a Discrete action, ordinal otherwise): it is
# what tests/test_identity.py runs.
_STARTS = ["start 1, ordinal", "start 0.1, ordinal", "start 0.01, ordinal"]
_CHOICES = ["start 1, categorical", "start 0.1, categorical", "start 0.01, categorical"]
GRID: dict[str, list[str]] = {
    "discrete": [*_STARTS, *_CHOICES],
    "multidiscrete": [*_STARTS, *_CHOICES],
    "multibinary": _STARTS,
    "box-d9": _STARTS,
    "box-d17": _STARTS,
    "masked": ["start 0.1, ordinal", "start 1, categorical", "start 0.1, categorical"],
    "masked-multidiscrete": ["start 0.1, ordinal", "start 0.1, categorical"],
}


class CountInvalid(gym.Wrapper):
    """Counts the actions a masked env receives that its mask forbids (sb3-contrib's envs do not check)."""

    def __init__(self, env: gym.Env):
        super().__init__(env)
        self.invalid = 0

    def action_masks(self) -> np.ndarray:
        return np.asarray(self.env.unwrapped.action_masks(), bool)  # type: ignore[attr-defined]

    def step(self, action: Any) -> Any:
        mask = self.action_masks()
        offsets = mask_bounds(np.atleast_1d(getattr(self.action_space, "nvec", [len(mask)])))[:-1]
        self.invalid += int(not mask[np.atleast_1d(action) + offsets].all())
        return self.env.step(action)


def make_env(task: str) -> Any:
    """The task's env (SB3's identity envs with 4 choices per dimension; sb3-contrib's masked envs, counted)."""
    from stable_baselines3.common import envs  # lazy: the workers import torch and SB3 themselves

    name = TASKS[task]["env"]
    if name == "InvalidActionEnvDiscrete":
        from sb3_contrib.common.envs import InvalidActionEnvDiscrete

        return CountInvalid(InvalidActionEnvDiscrete(dim=6, ep_length=50, n_invalid_actions=3))
    if name == "InvalidActionEnvMultiDiscrete":
        from sb3_contrib.common.envs import InvalidActionEnvMultiDiscrete

        return CountInvalid(InvalidActionEnvMultiDiscrete(dims=[4, 4], ep_length=50, n_invalid_actions=3))
    if name == "IdentityEnvBox":
        return envs.IdentityEnvBox(eps=0.5)
    return getattr(envs, name)(4)


PROBE_TASKS = ("discrete", "multidiscrete")  # unmasked identities: the state is the right action
PROBE_EVERY = 250  # env steps between two records of the temperature and the policy's probability of the answer


def temperature(model: Any) -> float:
    """The entropy coefficient now (automatic or fixed)."""
    import torch as th

    coefficient = th.exp(model.log_ent_coef.detach()) if model.ent_coef_optimizer else model.ent_coef_tensor
    return float(coefficient.item())


def probe(model: Any, task: str, n_samples: int = 64) -> dict[str, float]:
    """
    What the critic and the actor's step do over the integers of an identity task, at every state.

    ``critic_right``: the fraction of (state, dimension) where the critic's Q1 ranks the right integer first (the
    other dimensions held at theirs). ``step_right``: where the straight-through step of the actor's loss on the
    logits, ``dQ1(s, a)/dlogits`` averaged over ``n_samples`` STGS samples, is largest at the right integer.
    ``p_right``: the policy's mean probability of the right integer.

    :param model: a trained IntegerSAC on the task
    :param task: one of :data:`PROBE_TASKS`
    :return: the three fractions
    """
    import itertools

    import torch as th

    from benchmarks.runner.critic import straight_through_step
    from sb3_intsac.spaces import grid_value

    nvec = model.policy.nvec
    states = np.array(list(itertools.product(*(range(int(n)) for n in nvec))))  # (S, K): each is its own answer
    obs, _ = model.policy.obs_to_tensor(states[:, 0] if task == "discrete" else states)
    n = th.as_tensor(nvec, dtype=th.float32)
    right = th.as_tensor(states, dtype=th.float32)
    critic_right = []
    with th.no_grad():
        q_right = model.critic(obs, grid_value(right, n))[0][:, 0]
        for k, n_k in enumerate(nvec):
            q_wrong = []
            for value in range(int(n_k)):
                other = right.clone()
                other[:, k] = value
                q = model.critic(obs, grid_value(other, n))[0][:, 0]
                q_wrong.append(th.where(right[:, k] == value, -th.inf, q))
            critic_right.append(q_right > th.stack(q_wrong).max(dim=0).values)
        probability = th.softmax(model.actor.action_dist.block_logits(model.actor.get_logits(obs)), dim=-1)
    p_right = probability.gather(-1, th.as_tensor(states).unsqueeze(-1))
    step = th.as_tensor(
        straight_through_step(lambda o, a: model.critic(o, a)[0][:, 0], model, obs, n_samples).argmax(-1)
    )  # (S, K)
    return dict(
        critic_right=float(th.stack(critic_right).float().mean()),
        step_right=float((step == th.as_tensor(states)).float().mean()),
        p_right=float(p_right.mean()),
    )


def merge(task_kwargs: dict[str, Any], setting: dict[str, Any]) -> dict[str, Any]:
    """The task's keyword arguments with the setting's; ``categorical`` goes into ``policy_kwargs``."""
    kwargs = {**task_kwargs, "policy_kwargs": dict(task_kwargs.get("policy_kwargs", {}))}
    for key, value in setting.items():
        if key == "categorical":
            kwargs["policy_kwargs"]["categorical"] = value
        else:
            kwargs[key] = value
    return kwargs


def run_one(task: str, setting: str, seed: int) -> dict[str, Any]:
    """Train one model at the task's budget and score it as SB3's test does (20 deterministic episodes)."""
    import torch as th
    from stable_baselines3.common.callbacks import BaseCallback
    from stable_baselines3.common.evaluation import evaluate_policy

    from sb3_intsac import IntegerSAC

    th.set_num_threads(1)
    spec = TASKS[task]
    kwargs = merge(spec["kwargs"], SETTINGS[setting])
    if "n_bins" in spec:
        kwargs["policy_kwargs"]["n_bins"] = spec["n_bins"]
    env = make_env(task)
    curve: list[dict[str, float]] = []

    class Record(BaseCallback):
        """Every PROBE_EVERY steps: the temperature, and for a probe task the probability of the answer."""

        def _on_step(self) -> bool:
            if self.num_timesteps % PROBE_EVERY == 0:
                point = dict(step=self.num_timesteps, ent_coef=temperature(self.model))
                if task in PROBE_TASKS:
                    point["p_right"] = probe(self.model, task, n_samples=1)["p_right"]
                curve.append(point)
            return True

    start = time.perf_counter()
    model = IntegerSAC("MlpPolicy", env, seed=seed, **kwargs)
    model.learn(spec["steps"], callback=Record())
    wall_time = time.perf_counter() - start
    raw_eval_env = make_env(task)
    eval_env = model.wrap_eval_env(raw_eval_env)
    eval_env.seed(seed + 1000)
    rewards, _ = evaluate_policy(model, eval_env, n_eval_episodes=EVAL_EPISODES, return_episode_rewards=True)
    invalid = [getattr(e, "invalid", 0) for e in (env, raw_eval_env)]  # training, evaluation
    return dict(
        task=task,
        setting=setting,
        seed=seed,
        steps=spec["steps"],
        kwargs=json.loads(json.dumps(kwargs)),
        mean=float(np.mean(rewards)),
        rewards=[float(r) for r in rewards],
        maximum=spec["maximum"],
        final_ent_coef=temperature(model),
        categorical=list(model.policy.categorical),
        curve=curve,
        invalid_actions=dict(training=invalid[0], evaluation=invalid[1]),
        probe=probe(model, task) if task in PROBE_TASKS else None,
        wall_time=wall_time,
    )


def _run_file(out: Path, task: str, setting: str, seed: int) -> Path:
    return out / task / setting.replace(" ", "_").replace(",", "") / f"seed_{seed}.json"


def _work(out: Path, task: str, setting: str, seed: int) -> tuple[str, str, int, float]:
    result = run_one(task, setting, seed)
    write_atomic(_run_file(out, task, setting, seed), result)
    return task, setting, seed, result["mean"]


def table(out: Path, grid: dict[str, list[str]], seeds: int) -> str:
    """The markdown table of the finished runs under ``out``."""
    lines = [
        f"Final mean reward over {EVAL_EPISODES} deterministic episodes (SB3's bar: 90% of the maximum); "
        "per task and setting: mean over seeds [min, max], seeds at the bar, final temperature (median).",
        "",
        "| task | budget | setting | seeds | mean [min, max] | at the bar | final ent_coef |",
        "|---|---|---|---|---|---|---|",
    ]
    for task, settings in grid.items():
        for setting in settings:
            files = [_run_file(out, task, setting, seed) for seed in range(seeds)]
            runs = [json.loads(path.read_text()) for path in files if path.exists()]
            if not runs:
                continue
            means = np.array([run["mean"] for run in runs])
            bar = BAR / 100 * runs[0]["maximum"]
            coef = float(np.median([run["final_ent_coef"] for run in runs]))
            lines.append(
                f"| {task} | {runs[0]['steps']} | {setting} | {len(runs)} | {means.mean():.1f} "
                f"[{means.min():.1f}, {means.max():.1f}] | {int((means >= bar).sum())}/{len(runs)} | "
                f"{coef:.3g} |"
            )
    return "\n".join(lines) + "\n"


def probe_table(out: Path, grid: dict[str, list[str]], seeds: int, steps: tuple[int, ...] = (1000, 2000, 4000)) -> str:
    """
    The markdown table of the probe (:func:`probe`) and of the curves, for the tasks that have them.

    Per task and setting, means over seeds: the critic's and the step's right rankings at the end, and at each of
    ``steps`` the temperature and the policy's probability of the right integer.
    """
    at = " | ".join(f"ent_coef / p_right at {step}" for step in steps)
    lines = [
        "The probe after training (mean over seeds): `critic_right`, the fraction of (state, dimension) where "
        "the critic ranks the right integer first; `step_right`, where the actor's straight-through step "
        "favours it; then the temperature and the policy's mean probability of the right integer during "
        "training.",
        "",
        f"| task | setting | seeds | critic_right | step_right | {at} |",
        "|---|---|---|---|---|" + "---|" * len(steps),
    ]
    for task, settings in grid.items():
        if task not in PROBE_TASKS:
            continue
        for setting in settings:
            files = [_run_file(out, task, setting, seed) for seed in range(seeds)]
            runs = [json.loads(path.read_text()) for path in files if path.exists()]
            runs = [run for run in runs if run.get("probe")]
            if not runs:
                continue
            critic = np.mean([run["probe"]["critic_right"] for run in runs])
            step = np.mean([run["probe"]["step_right"] for run in runs])
            cells = []
            for when in steps:
                points = [next(p for p in run["curve"] if p["step"] == when) for run in runs]
                cells.append(f"{np.mean([p['ent_coef'] for p in points]):.3g} / {np.mean([p['p_right'] for p in points]):.2f}")
            lines.append(f"| {task} | {setting} | {len(runs)} | {critic:.2f} | {step:.2f} | {' | '.join(cells)} |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", nargs="+", default=list(TASKS), choices=list(TASKS))
    parser.add_argument(
        "--settings", nargs="+", choices=list(SETTINGS), help="settings for every task (default: each task's own grid, GRID)"
    )
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--workers", type=int, default=os.cpu_count() or 1)
    parser.add_argument("--out", type=Path, default=Path("results/identity"))
    args = parser.parse_args(argv)
    if args.seeds < 1 or args.workers < 1:
        parser.error("--seeds and --workers must be at least 1")
    grid = {task: args.settings or GRID[task] for task in args.tasks}
    todo = [
        (task, setting, seed)
        for seed in range(args.seeds)
        for task in args.tasks
        for setting in grid[task]
        if not _run_file(args.out, task, setting, seed).exists()
    ]
    print(f"{len(todo)} runs to do under {args.out}", flush=True)
    with ProcessPoolExecutor(args.workers, initializer=exit_with_parent, initargs=(os.getpid(),)) as pool:
        futures = [pool.submit(_work, args.out, *job) for job in todo]
        for done, future in enumerate(as_completed(futures), 1):
            task, setting, seed, mean = future.result()
            print(f"[{done}/{len(todo)}] {task} / {setting} / seed {seed}: {mean:.1f}", flush=True)
    text = table(args.out, grid, args.seeds) + "\n" + probe_table(args.out, grid, args.seeds)
    write_text_atomic(args.out / "table.md", text)
    print(text)


if __name__ == "__main__":
    main()

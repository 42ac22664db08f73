"""
What the critic of a trained integer SAC run has learned: its scale against the returns, and (PowerGym) whether it
tells one integer from another.

For a run of a ``benchmarks.compare`` results folder (the final checkpoint of ``--algo``'s ``--seed``, with its
replay buffer), it prints and writes (``--out``, JSON):

* the entropy coefficient, the entropy target, the maximal entropy ``sum_k log n_k`` and the policy's mean
  entropy on the buffer's states, in all and per action dimension;
* the critic's soft value on the buffer, ``mean min_i Q_i(s, a)``, next to the discounted return of the buffer's
  rewards (in the order they were played; across a time limit it continues, as the critic's bootstrap does there, e.g. from one
  PowerGym day to the next; at a terminal state, such as a fall of a PyBullet walker, it starts again) and the
  largest discounted entropy bonus, ``alpha * H / (1 - gamma)``: a soft Q above ``return + bonus`` overestimates;
* the episodes of the buffer, the policy as it acted in training (sampled actions, where the evaluations take the
  argmax): per window of env steps, how many ended in it, their mean and best return, their mean length and the
  fraction that reached a time limit; a stochastic policy that does better than its argmax shows here;
* per action dimension, on the buffer's states (:func:`benchmarks.runner.critic.integer_sweep`): the critic's Q
  over the dimension's integers with the other dimensions at the policy's argmax: its mean spread, how much more it
  values its own best integer than the policy's, how often the two agree, how often either is at an end of the grid,
  and how often the
  slope ``dQ/da_k`` at the policy's action (what the straight-through gradient follows) points toward the critic's
  best integer;
* on a PowerGym env, per action dimension, on the first state of a test day: the spread (max - min) of the
  critic's Q over the dimension's integers (the other dimensions at the policy's argmax) next to the spread of
  what it estimates, the day's true return when the first hour's action has that integer in that dimension (the policy's argmax
  everywhere else and in the later hours; a day's choices do not reach the next day, whose devices start
  afresh), and the integer each prefers. A critic whose spread is a small fraction of the true one cannot steer
  the actor: the straight-through gradient then follows its slight slopes to an end of the grid.

A run that normalizes (``VecNormalize``) is probed as it acts: its observations are normalized with the final
checkpoint's statistics, and where it normalizes rewards too its Q values are multiplied by the return scale of
those statistics (``reward_scale`` in the numbers), so that they are in the env's units.

    python -m benchmarks.probes.critic_probe --results docs/benchmarks/critic_probe/tuned --env PowerGym-123Bus-v0 \\
        --seed 0 --out docs/benchmarks/critic_probe/tuned.json
"""

import argparse
import json
import sys
from pathlib import Path
from typing import Any

import numpy as np
import torch as th

from benchmarks.runner.algos import is_powergym
from benchmarks.runner.critic import integer_sweep
from benchmarks.runner.results import write_text_atomic
from benchmarks.runner.trained import (
    add_run_arguments,
    best_run,
    checkpoint_statistics,
    evaluation_env,
    final_checkpoint,
    run_day,
)
from sb3_intsac import zoo
from sb3_intsac.common import IntegerActionsMixin
from sb3_intsac.masks import has_action_masks
from sb3_intsac.spaces import grid_value

# integers of a dimension that the per-dimension probe tries: all of them up to this many, else every other one
MAX_VALUES = 17


def probe_values(n: int) -> list[int]:
    """The integers of an ``n``-point dimension that the probe holds: all, or an even spread of at most 17 with both ends."""
    if n <= MAX_VALUES:
        return list(range(n))
    return sorted({int(round(v)) for v in np.linspace(0, n - 1, MAX_VALUES)})


def discounted_returns(rewards: np.ndarray, gamma: float, terminals: np.ndarray | None = None) -> np.ndarray:
    """
    ``G_t = r_t + gamma (1 - terminal_t) G_{t+1}`` over the whole sequence, shape ``(T,)``.

    :param rewards: the rewards in order, shape ``(T,)``
    :param gamma: the discount
    :param terminals: 1 where step ``t`` ended its episode in a terminal state (the return does not go on past it),
        shape ``(T,)``; None: no terminal states (time limits are bootstrapped, so the return goes on across them)
    """
    returns = np.empty(len(rewards))
    running = 0.0
    for t in range(len(rewards) - 1, -1, -1):
        go_on = 1.0 if terminals is None else 1.0 - float(terminals[t])
        running = float(rewards[t]) + gamma * go_on * running
        returns[t] = running
    return returns


def training_episodes(
    rewards: np.ndarray, dones: np.ndarray, timeouts: np.ndarray, first_step: int, window: int
) -> list[dict[str, Any]]:
    """
    The episodes of a buffer (in the order they were played), per window of ``window`` env steps by where they ended.

    :param rewards: the rewards in order, shape ``(T,)``
    :param dones: 1 where step ``t`` ended its episode (a terminal state or a time limit), shape ``(T,)``
    :param timeouts: 1 where that end was a time limit, shape ``(T,)``
    :param first_step: the env step of ``rewards[0]`` (the run's steps before it are no longer in the buffer)
    :param window: env steps per window, > 0
    :return: per window that some episode ended in: ``steps`` (its first and one past its last env step),
        ``episodes``, ``mean_return``, ``best_return``, ``mean_length``, ``time_limits`` (the fraction of them that
        ended at a time limit). An episode that began before ``first_step`` counts only its steps in the buffer.
    """
    if window <= 0:
        raise ValueError(f"window must be > 0, got {window}")
    ends = np.flatnonzero(np.asarray(dones) > 0)
    starts = np.r_[0, ends[:-1] + 1].astype(int)
    sums = np.r_[0.0, np.cumsum(rewards, dtype=np.float64)]
    returns, lengths = sums[ends + 1] - sums[starts], ends - starts + 1
    windows = (first_step + ends) // window
    rows = []
    for w in np.unique(windows):
        m = windows == w
        rows.append(
            dict(
                steps=[int(w * window), int((w + 1) * window)],
                episodes=int(m.sum()),
                mean_return=float(returns[m].mean()),
                best_return=float(returns[m].max()),
                mean_length=float(lengths[m].mean()),
                time_limits=float(np.asarray(timeouts)[ends[m]].mean()),
            )
        )
    return rows


def probe_dimensions(
    args: argparse.Namespace, result: dict[str, Any], model: Any, normalized: Any, reward_scale: float
) -> dict[str, Any]:
    """
    PowerGym: per action dimension, the critic's Q and the true return of the first test day with the first hour's
    integer held at each of the dimension's values (:func:`probe_values`); prints the table.

    :return: ``day``, ``policy_return``, ``policy_action`` and ``dimensions`` (one dict per dimension)
    """
    from sb3_intsac.envs.powergym.env import profile_split  # lazy: the PowerGym envs need the powergym extra (dss-python)

    run, nvec = result["run"], np.asarray(model.policy.nvec)
    env = evaluation_env(result)  # with the entry's env wrappers: the model's own observation
    if has_action_masks(env):
        print(
            f"error: {args.env} with {run['eval_env_kwargs']} has action masks; the probe holds a dimension at "
            "every integer, which a mask forbids",
            file=sys.stderr,
        )
        sys.exit(2)
    day = int(profile_split(env.unwrapped.num_profiles, "test")[0])

    def day_with(first_hour: dict[int, int]) -> tuple[float, np.ndarray, np.ndarray]:
        """The day's return with ``first_hour``'s integers in the first action; the first state and action."""
        first: list[np.ndarray] = []

        def act(obs: np.ndarray) -> np.ndarray:
            action = np.asarray(model.predict(normalized(obs), deterministic=True)[0]).copy()
            if not first:
                first.extend((obs.copy(), action.copy()))
                for k, value in first_hour.items():
                    action[k] = value
            return action

        total = run_day(env, day, act)[1]
        return total, first[0], first[1]

    policy_return, first_obs, first_action = day_with({})
    numbers: dict[str, Any] = dict(day=day, policy_return=policy_return, policy_action=first_action.tolist(), dimensions=[])
    obs_tensor = th.as_tensor(normalized(first_obs[None]), dtype=th.float32)
    for k, n in enumerate(nvec):
        values = probe_values(int(n))
        true = [day_with({k: v})[0] for v in values]
        held = np.repeat(first_action[None].astype(np.float32), len(values), 0)
        held[:, k] = values
        with th.no_grad():
            critic = th.cat(
                model.critic(obs_tensor.repeat(len(values), 1), th.as_tensor(grid_value(held, nvec.astype(np.float32)))), 1
            )
        critic_q = critic.min(1).values.numpy() * reward_scale
        numbers["dimensions"].append(
            dict(
                dimension=k,
                n=int(n),
                policy=int(first_action[k]),
                values=values,
                true_returns=[round(t, 3) for t in true],
                critic_q=[round(float(c), 3) for c in critic_q],
                true_best=values[int(np.argmax(true))],
                critic_best=values[int(np.argmax(critic_q))],
                true_spread=float(max(true) - min(true)),
                critic_spread=float(critic_q.max() - critic_q.min()),
            )
        )
    env.close()

    print(f"test day {day}: policy return {policy_return:.2f}")
    print("| dimension | n | policy | true best | critic best | true spread | critic spread |")
    print("|---|---|---|---|---|---|---|")
    for row in numbers["dimensions"]:
        print(
            f"| {row['dimension']} | {row['n']} | {row['policy']} | {row['true_best']} | {row['critic_best']} | "
            f"{row['true_spread']:.1f} | {row['critic_spread']:.2f} |"
        )
    return numbers


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.probes.critic_probe``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.probes.critic_probe",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add_run_arguments(parser)
    parser.add_argument(
        "--window", type=int, default=10_000, help="env steps per row of the buffer's episodes (default: %(default)s)"
    )
    parser.add_argument("--out", type=Path, help="JSON file of the numbers (default: print only)")
    args = parser.parse_args(argv)

    zoo.import_env_packages()
    try:
        result = best_run(args.results, args.env, args.algo, args.seed)
        run = result["run"]
        found, model = final_checkpoint(result, args.checkpoint_dir)
        if not isinstance(model, IntegerActionsMixin):
            raise ValueError(f"{run['algo']} is a continuous learner: the probe reads an integer policy's grid")
        if found.replay_buffer is None:
            raise ValueError(f"the final checkpoint {found.folder} has no replay buffer")
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    statistics = checkpoint_statistics(found)  # the buffer holds raw observations and rewards

    def normalized(obs: np.ndarray) -> np.ndarray:
        """Observations (one or a batch) as the model sees them."""
        return obs if statistics is None else statistics.normalize_obs(obs).astype(np.float32)

    # The critic of a run that normalizes rewards learned returns in units of VecNormalize's return scale: its Q
    # in the env's units is Q times that scale (its statistics at the end of training, before clipping)
    reward_scale = (
        float(np.sqrt(statistics.ret_rms.var + statistics.epsilon))
        if statistics is not None and statistics.norm_reward
        else 1.0
    )
    model.load_replay_buffer(found.replay_buffer)
    nvec = np.asarray(model.policy.nvec)
    buffer = model.replay_buffer
    size = buffer.size()
    # in the order they were played: a full buffer's oldest step is at ``pos`` (of the first env)
    order = (np.arange(size) + buffer.pos) % size if buffer.full else np.arange(size)
    rewards, dones, timeouts = (a[order, 0] for a in (buffer.rewards, buffer.dones, buffer.timeouts))
    # a terminal state: an episode's end that is not a time limit (SB3 keeps the time limits apart in ``timeouts``)
    terminals = dones * (1 - timeouts)
    alpha = float(th.exp(model.log_ent_coef).item()) if model.log_ent_coef is not None else float(model.ent_coef_tensor)
    batch = np.arange(0, size, max(1, size // 2000))
    observations = th.as_tensor(normalized(buffer.observations[order[batch], 0]))
    actions = th.as_tensor(buffer.actions[order[batch], 0])
    with th.no_grad():
        q = th.cat(model.critic(observations, actions), 1).min(1).values.numpy() * reward_scale
        logits = model.actor.get_logits(observations)
        distribution = model.actor.action_dist.proba_distribution(logits)
        entropy = float(distribution.entropy().mean())
        per_dimension = distribution.entropy_per_dimension().mean(0).tolist()
        policy = distribution.logits.argmax(-1).numpy()
    sweep = integer_sweep(lambda o, a: th.cat(model.critic(o, a), 1).min(1).values * reward_scale, observations, policy, nvec)
    maximal = float(np.log(nvec).sum())
    numbers: dict[str, Any] = dict(
        env=args.env,
        algo=args.algo,
        seed=run["seed"],
        timesteps=found.num_timesteps,
        ent_coef=alpha,
        target_entropy=float(model.target_entropy) if model.log_ent_coef is not None else None,
        maximal_entropy=maximal,
        policy_entropy=entropy,
        policy_entropy_per_dimension=per_dimension,
        gamma=model.gamma,
        soft_q=float(q.mean()),
        discounted_return=float(discounted_returns(rewards, model.gamma, terminals)[batch].mean()),
        largest_entropy_bonus=alpha * maximal / (1 - model.gamma) * reward_scale,
        reward_scale=reward_scale,
        training_episodes=training_episodes(
            rewards, dones, timeouts, found.num_timesteps // buffer.n_envs - size, args.window
        ),
        integer_sweep=sweep,
    )

    print(
        f"{args.env} {args.algo} seed {run['seed']} at {found.num_timesteps} steps: ent_coef {alpha:.4g}, "
        f"entropy {entropy:.2f} nats (target {numbers['target_entropy']}, maximal {maximal:.2f}; per dimension "
        f"{', '.join(f'{h:.2f}' for h in per_dimension)} of {', '.join(f'{np.log(n):.2f}' for n in nvec)})"
    )
    print(
        f"soft Q on the buffer {numbers['soft_q']:.1f}; discounted return {numbers['discounted_return']:.1f}, "
        f"at most {numbers['largest_entropy_bonus']:.1f} of entropy bonus on top"
    )
    print("| env steps | episodes ended | mean return | best return | mean length | at a time limit |")
    print("|---|---|---|---|---|---|")
    for row in numbers["training_episodes"]:
        print(
            f"| {row['steps'][0]}-{row['steps'][1]} | {row['episodes']} | {row['mean_return']:.1f} | "
            f"{row['best_return']:.1f} | {row['mean_length']:.1f} | {row['time_limits']:.0%} |"
        )
    print(f"the critic over each dimension's integers (the others at the policy's argmax), on {len(batch)} buffer states:")
    print(
        "| dimension | n | Q spread | best - policy | policy is best | best at an end | policy at an end | slope toward best |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for row in sweep:
        toward = "-" if row["slope_toward_best"] is None else f"{row['slope_toward_best']:.0%}"
        print(
            f"| {row['dimension']} | {row['n']} | {row['spread']:.2f} | {row['gain']:.2f} | {row['policy_is_best']:.0%} | "
            f"{row['best_at_an_end']:.0%} | {row['policy_at_an_end']:.0%} | {toward} |"
        )
    if is_powergym(args.env):
        numbers.update(probe_dimensions(args, result, model, normalized, reward_scale))
    if args.out is not None:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        write_text_atomic(args.out, json.dumps(numbers, indent=1) + "\n")


if __name__ == "__main__":
    main()

"""
What an integer SAC run does over its first steps: the automatic temperature, the policy's entropy, the critic's
spread over the integers, and the training episodes that end before their time limit (on Acrobot-v1: that reach
the goal).

It trains one finished run of a ``benchmarks.compare`` results folder again from step 0, with the run's own
specification (preset, env, algorithm, seed, YAML entry, evaluations), up to ``--timesteps``, and every
``--every`` env steps it reads, on the last ``--every`` states of the replay buffer:

* ``ent_coef`` (the temperature) and ``target_entropy``;
* the policy's mean entropy (nats, over all dimensions; the maximum is ``sum_k log n_k``) and its mean
  probability of its own most likely integer;
* the critic on those states (:func:`benchmarks.runner.critic.integer_sweep`): ``min_i Q_i`` of the
  actions taken, its spread over each dimension's integers (max - min), how often the critic's best integer
  is the policy's most likely one, and how often the actor's straight-through step (the critic's part of it, over
  16 samples, :func:`benchmarks.runner.critic.straight_through_step`) raises the critic's best integer most;
* the training episodes that ended in the window, how many of them before the time limit, and how many did so
  since step 0;
* the deterministic evaluation of the run at that step, where the run has one there.

The evaluations are the run's own (the same callback, episodes and schedule), and the probe reads the model
without drawing random numbers, so a run that trains the same way again has the result file's curve: the JSON
records both and whether they agree (``reproduced``). One JSON file per run under ``--out``, written atomically
after every row (``status`` "partial" until the run is done; a finished one is skipped), then ``table.md`` there
from all of them. ``--params`` (with a ``--label``) trains a variant of the run instead (its entry's keys
overridden as by ``benchmarks.compare``)::

    python -m benchmarks.probes.exploration --results docs/benchmarks/classic --env Acrobot-v1 --algo intsac-cat \\
        --seeds 0 1 --timesteps 50000 --out docs/benchmarks/classic-probe
    python -m benchmarks.probes.exploration --results docs/benchmarks/classic --env Acrobot-v1 --algo intsac-cat \\
        --seeds 1 --timesteps 50000 --out docs/benchmarks/classic-probe --label expectation \\
        --params policy_kwargs="'dict(net_arch=[256, 256], categorical_expectation=True)'"
"""

import argparse
import contextlib
import dataclasses
import io
import json
import sys
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
from stable_baselines3.common.callbacks import BaseCallback

from benchmarks.runner.algos import Run
from benchmarks.runner.critic import integer_sweep, straight_through_step
from benchmarks.runner.results import read_result, result_path, write_atomic, write_text_atomic
from benchmarks.runner.spec import add_params_argument
from benchmarks.runner.zoo import experiment_manager, run_evaluation
from sb3_intsac import zoo
from sb3_intsac.common import IntegerActionsMixin


class Trace(BaseCallback):
    """
    Every ``every`` env steps, the numbers of the module's docstring; stops training at ``until`` env steps.

    :param every: env steps between two rows (and the size of the buffer window they read), > 0
    :param until: the env steps to train
    :param evaluation: the run's evaluation callback (its latest result is reported where it is of this step)
    :param on_row: called with the rows so far after each new one (to save them as they come)
    """

    def __init__(self, every: int, until: int, evaluation: Any, on_row: Callable[[list[dict[str, Any]]], None] | None = None):
        super().__init__()
        self.every, self.until, self.evaluation, self.on_row = every, until, evaluation, on_row
        self.rows: list[dict[str, Any]] = []
        self.ended = self.reached = 0  # episodes since the last row, and those that ended before a time limit
        self.reached_total = 0

    def _on_step(self) -> bool:
        for done, info in zip(self.locals["dones"], self.locals["infos"], strict=True):
            if done:
                self.ended += 1
                self.reached += int(not info.get("TimeLimit.truncated", False))
        if self.num_timesteps % self.every == 0:
            self.rows.append(self.row())
            if self.on_row is not None:
                self.on_row(self.rows)
        return self.num_timesteps < self.until

    def row(self) -> dict[str, Any]:
        """The numbers at this step (see the module's docstring)."""
        model = self.model
        buffer = model.replay_buffer
        size = buffer.size()
        last = (buffer.pos - 1 - np.arange(min(self.every, size))) % buffer.buffer_size
        observations = buffer.observations[last, 0]
        normalize = model.get_vec_normalize_env()
        if normalize is not None:  # the buffer holds raw observations
            observations = normalize.normalize_obs(observations)
        obs = th.as_tensor(np.asarray(observations, dtype=np.float32))
        actions = th.as_tensor(buffer.actions[last, 0])

        def soft_q(o: Any, a: Any) -> Any:
            return th.cat(model.critic(o, a), 1).min(1).values

        with th.no_grad():
            distribution = model.actor.action_dist.proba_distribution(model.actor.get_logits(obs))
            entropy = float(distribution.entropy().mean())
            probabilities = th.softmax(distribution.logits, -1)
            top = float(probabilities.max(-1).values.mean())
            policy = distribution.logits.argmax(-1).numpy()
            q = float(soft_q(obs, actions).mean())
        with th.random.fork_rng():  # the step's STGS samples leave the training's random numbers as they were
            step = straight_through_step(soft_q, model, obs)
        sweep = integer_sweep(soft_q, obs, policy, np.asarray(model.policy.nvec), step)
        alpha = float(th.exp(model.log_ent_coef).item()) if model.log_ent_coef is not None else float(model.ent_coef_tensor)
        self.reached_total += self.reached
        evaluation = self.evaluation
        evaluated = (
            float(evaluation.last_mean_reward)
            if evaluation.evaluations_timesteps and evaluation.evaluations_timesteps[-1] == self.num_timesteps
            else None
        )
        row = dict(
            timesteps=int(self.num_timesteps),
            ent_coef=alpha,
            target_entropy=float(model.target_entropy) if model.log_ent_coef is not None else None,
            policy_entropy=entropy,
            top_probability=top,
            soft_q=q,
            q_spread=[d["spread"] for d in sweep],
            critic_best_is_policy=[d["policy_is_best"] for d in sweep],
            step_toward_best=[d["step_toward_best"] for d in sweep],
            episodes=self.ended,
            reached=self.reached,
            reached_total=self.reached_total,
            evaluation=evaluated,
        )
        self.ended = self.reached = 0
        print(
            f"  {row['timesteps']}: ent_coef {alpha:.3g}, entropy {entropy:.3f}, top {top:.2f}, Q {q:.1f}, "
            f"spread {', '.join(f'{s:.3f}' for s in row['q_spread'])}, critic's best = policy's "
            f"{', '.join(f'{b:.0%}' for b in row['critic_best_is_policy'])}, step toward it "
            f"{', '.join(f'{b:.0%}' for b in row['step_toward_best'])}, episodes {row['episodes']} "
            f"({row['reached']} before the limit, {self.reached_total} in all)"
            + ("" if evaluated is None else f", evaluation {evaluated:.1f}"),
            flush=True,
        )
        return row


def trace_run(
    result: dict[str, Any],
    timesteps: int,
    every: int,
    params: dict[str, Any] | None = None,
    on_row: Callable[[list[dict[str, Any]]], None] | None = None,
) -> dict[str, Any]:
    """
    Train the run of ``result`` again from step 0 up to ``timesteps`` and trace it (one torch thread).

    :param params: overrides of the run's entry (``benchmarks.compare``'s ``--params``): a variant of the run
    :param on_row: called with the rows so far after each new one (:class:`Trace`)
    :return: ``run``, ``timesteps``, ``every``, ``rows`` (one per ``every`` env steps), ``curve`` (the run's own
        evaluations up to ``timesteps``: steps and mean) and ``reproduced`` (every evaluation of the trace equals
        the curve's of the same step; None for a variant)
    """
    th.set_num_threads(1)
    run = Run(**{**result["run"], "checkpoint": None})
    if params:
        run = dataclasses.replace(run, params={**run.params, **params})
    with tempfile.TemporaryDirectory(prefix="sb3_intsac_probe_") as log_folder:
        manager = experiment_manager(run, log_folder)
        with contextlib.redirect_stdout(io.StringIO()):  # rl_zoo3's account of the hyperparameters and paths
            model, _ = manager.setup_experiment()
        if not isinstance(model, IntegerActionsMixin):
            raise ValueError(f"{run.algo} is a continuous learner: the probe reads an integer policy")
        eval_env = manager.create_envs(manager.n_eval_envs, eval_env=True)
        evaluation = run_evaluation(run, manager, eval_env, log_folder)
        trace = Trace(every, timesteps, evaluation, on_row)
        model.learn(run.timesteps, callback=[*manager.callbacks, evaluation, trace])
        env = model.get_env()
        if env is not None:
            env.close()
        eval_env.close()
    curve = [dict(timesteps=p["timesteps"], mean=p["mean"]) for p in result["curve"] if p["timesteps"] <= timesteps]
    by_step = {p["timesteps"]: p["mean"] for p in curve}
    evaluated = [r for r in trace.rows if r["evaluation"] is not None]
    reproduced = (
        None
        if params
        else bool(evaluated)
        and all(r["timesteps"] in by_step and np.isclose(r["evaluation"], by_step[r["timesteps"]]) for r in evaluated)
    )
    return dict(
        run=dataclasses.asdict(run), timesteps=timesteps, every=every, rows=trace.rows, curve=curve, reproduced=reproduced
    )


def partial_saver(
    out: Path, result: dict[str, Any], timesteps: int, every: int, params: dict[str, Any]
) -> Callable[[list[dict[str, Any]]], None]:
    """What saves the rows so far to ``out`` as a partial trace (a stopped probe keeps them; a re-run starts again)."""
    run = {**result["run"], "checkpoint": None}
    curve = [dict(timesteps=p["timesteps"], mean=p["mean"]) for p in result["curve"] if p["timesteps"] <= timesteps]

    def save(rows: list[dict[str, Any]]) -> None:
        partial = dict(run=run, timesteps=timesteps, every=every, rows=rows, curve=curve, reproduced=None)
        write_atomic(out, {**partial, "params": params, "status": "partial"})

    return save


def table(traces: list[dict[str, Any]]) -> str:
    """``table.md``: one block per traced run, one row per ``every`` env steps."""
    lines = [
        "# What integer SAC does over its first steps",
        "",
        "`python -m benchmarks.probes.exploration` (its docstring defines each column; the spread and the critic's best",
        "are per action dimension). Written by the probe from the JSON files beside this one.",
        "",
    ]
    for t in traces:
        run = t["run"]
        lines += [
            f"## {run['env']} {run['algo']} seed {run['seed']}"
            + "".join(f", {key}={value}" for key, value in t.get("params", {}).items()),
            "",
            (
                f"Trained again from step 0 to {t['rows'][-1]['timesteps'] if t['rows'] else 0} of {t['timesteps']} "
                "env steps (stopped there: a partial trace)"
                if t.get("status") == "partial"
                else f"Trained again from step 0 to {t['timesteps']} env steps"
            )
            + "; the evaluations "
            + (
                "of this variant beside the result file's (its run without the variant)."
                if t["reproduced"] is None
                else "equal the result file's (the same run)."
                if t["reproduced"]
                else "differ from the result file's."
            ),
            "",
            "| env steps | ent_coef | target | entropy | top probability | Q | Q spread | critic's best = policy's | "
            "step toward the critic's best | episodes | before the limit | in all | evaluation | result file |",
            "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|",
        ]
        by_step = {p["timesteps"]: p["mean"] for p in t["curve"]}
        for r in t["rows"]:
            target = "-" if r["target_entropy"] is None else f"{r['target_entropy']:.3f}"
            evaluated = "" if r["evaluation"] is None else f"{r['evaluation']:.1f}"
            recorded = f"{by_step[r['timesteps']]:.1f}" if r["timesteps"] in by_step else ""
            lines.append(
                f"| {r['timesteps']} | {r['ent_coef']:.3g} | {target} | {r['policy_entropy']:.3f} | "
                f"{r['top_probability']:.2f} | {r['soft_q']:.1f} | {', '.join(f'{s:.3f}' for s in r['q_spread'])} | "
                f"{', '.join(f'{b:.0%}' for b in r['critic_best_is_policy'])} | "
                f"{', '.join(f'{b:.0%}' for b in r['step_toward_best'])} | {r['episodes']} | {r['reached']} | "
                f"{r['reached_total']} | {evaluated} | {recorded} |"
            )
        lines.append("")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.probes.exploration``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.probes.exploration",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument("--results", type=Path, required=True, help="a benchmarks.compare results folder")
    parser.add_argument("--env", required=True, help="an env id of that folder")
    parser.add_argument("--algo", required=True, help="an integer learner of that folder (e.g. intsac-cat)")
    parser.add_argument("--seeds", type=int, nargs="+", required=True, help="the runs to trace")
    parser.add_argument("--timesteps", type=int, required=True, help="env steps to train each again")
    parser.add_argument("--every", type=int, default=2500, help="env steps between two rows (default: %(default)s)")
    add_params_argument(parser, "overrides of the run's YAML entry, as benchmarks.compare's --params: a variant of the run")
    parser.add_argument("--label", help="the variant's name in its JSON file's name (needed with --params)")
    parser.add_argument("--out", type=Path, required=True, help="folder of the JSON files and table.md")
    args = parser.parse_args(argv)
    if args.every <= 0 or args.timesteps < args.every:
        parser.error(f"--every must be > 0 and at most --timesteps, got {args.every} and {args.timesteps}")
    if bool(args.params) != bool(args.label):
        parser.error("--params and --label go together: a variant's file is named by its label")
    params = dict(args.params)

    zoo.register_algorithm()
    zoo.import_env_packages()
    for seed in args.seeds:
        source = result_path(args.results, args.env, args.algo, seed)
        if not source.exists():
            print(f"error: no finished run of {args.algo} seed {seed} on {args.env} in {args.results}", file=sys.stderr)
            sys.exit(2)
        out = args.out / f"{args.env}-{args.algo}{'-' + args.label if args.label else ''}-seed_{seed}.json"
        done = json.loads(out.read_text()) if out.exists() else {}
        if done.get("status", "done") == "done" and done.get("timesteps") == args.timesteps:
            print(f"{out} is done: skipped")
            continue
        result = read_result(source)
        if result["run"]["timesteps"] < args.timesteps:
            parser.error(f"the run has {result['run']['timesteps']} env steps, fewer than --timesteps {args.timesteps}")
        print(f"{args.env} {args.algo} seed {seed}: training again to {args.timesteps} env steps", flush=True)
        try:
            args.out.mkdir(parents=True, exist_ok=True)

            save_rows = partial_saver(out, result, args.timesteps, args.every, params)
            traced = {**trace_run(result, args.timesteps, args.every, params, save_rows), "params": params, "status": "done"}
        except ValueError as error:
            print(f"error: {error}", file=sys.stderr)
            sys.exit(2)
        write_atomic(out, traced)
    traces = [json.loads(p.read_text()) for p in sorted(args.out.glob("*.json"))]
    write_text_atomic(args.out / "table.md", table(traces))
    print(f"wrote {args.out / 'table.md'}")


if __name__ == "__main__":
    main()

"""
Scores aggregated over tasks, with the statistics of ``rliable`` (Agarwal et al. 2021, "Deep reinforcement learning
at the edge of the statistical precipice"): the interquartile mean (IQM) of normalized scores with stratified
bootstrap confidence intervals, the ratio of two algorithms' IQMs, the probability of improvement and performance
profiles.

    python -m benchmarks.aggregate docs/benchmarks/bullet-1e5

reads a ``benchmarks.compare`` results folder (or several, read as one, with ``--dest``) and writes beside it:

* ``aggregate.md``: per task and algorithm the final score (the mean of a run's last :data:`LAST_EVALUATIONS`
  evaluations; mean and standard deviation over seeds, ``ddof=1``), its normalized score, and across the tasks the
  IQM of the normalized scores with its 95% stratified bootstrap interval, each integer algorithm's IQM over its
  continuous parent's (``intsac-d17`` / ``sac``) with its interval, and the probability of improvement P(X > Y);
* ``aggregate.json``: the same numbers;
* ``<preset>-aggregate.png``: the IQMs with their intervals, the performance profiles (the fraction of runs whose
  normalized score exceeds tau, with 95% bands) and the probabilities of improvement.

Normalized score: ``(score - random) / (reference - random)`` per task, where ``random`` is the mean final return
of the folder's ``random`` runs on that task (``benchmarks.compare --algos random``) and ``reference`` is SB3's
published continuous SAC result for the task (:data:`REFERENCE_SCORES`, from rl-baselines3-zoo's benchmark table),
so 0 is a uniform random policy and 1 is SB3's SAC at its full budget. An algorithm is aggregated over the seeds that
all its tasks have (rliable's matrices are runs x tasks); the tables say how many.
"""

import argparse
import json
import sys
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Any, NamedTuple

import numpy as np

from benchmarks.report import markdown_table
from benchmarks.runner.algos import BASELINES, parse_algo
from benchmarks.runner.results import atomic_path, write_text_atomic
from benchmarks.runner.statistics import seed_std
from benchmarks.runner.tables import add_results_arguments, group_results, label, read_for_writing, style
from sb3_intsac.family import CONTINUOUS_PARENT

LAST_EVALUATIONS = 3  # a run's final score: the mean of its last evaluations (one evaluation swings too much)
CONFIDENCE = 0.95
BOOTSTRAP_REPS = 5_000  # rliable resamples in Python: 5000 take about a minute for four tasks
PROFILE_TAUS = np.linspace(0.0, 1.5, 61)  # normalized-score thresholds of the performance profiles
SOURCE = (
    "rl-baselines3-zoo benchmark.md (github.com/DLR-RM/rl-baselines3-zoo, commit 0088472): sac, mean reward of "
    "the trained agent, deterministic policy"
)


class Reference(NamedTuple):
    """A task's score 1: SB3's continuous SAC, as rl-baselines3-zoo published it."""

    score: float
    budget: int  # env steps it was trained for
    source: str


REFERENCE_SCORES = {
    "HalfCheetahBulletEnv-v0": Reference(2792.170, 1_000_000, SOURCE),
    "HopperBulletEnv-v0": Reference(2603.494, 1_000_000, SOURCE),
    "Walker2DBulletEnv-v0": Reference(2292.266, 1_000_000, SOURCE),
    "ReacherBulletEnv-v0": Reference(18.062, 300_000, SOURCE),  # the zoo's Reacher entry trains 3e5 steps
}
TASK_COLUMNS = ("env", "algorithm", "seeds", "final score", "normalized", "random", "reference")
AGGREGATE_COLUMNS = ("algorithm", "tasks", "seeds per task", "IQM [95% CI]", "mean [95% CI]")
RATIO_COLUMNS = ("X", "Y", "IQM(X) / IQM(Y) [95% CI]", "P(X > Y) [95% CI]")


def final_score(result: dict[str, Any]) -> float:
    """
    A run's final score: the mean return of its last :data:`LAST_EVALUATIONS` evaluations (all of them if it has
    fewer).
    """
    return float(np.mean([point["mean"] for point in result["curve"][-LAST_EVALUATIONS:]]))


def normalized(scores: Sequence[float] | np.ndarray, random: float, reference: float) -> np.ndarray:
    """
    ``(scores - random) / (reference - random)``.

    :raise ValueError: where the reference is not above the random policy's score (no scale to normalize by)
    """
    if not reference > random:
        raise ValueError(f"the reference score {reference:.4g} is not above the random policy's {random:.4g}")
    return (np.asarray(scores, dtype=float) - random) / (reference - random)


#: The fewest seeds on every task an algorithm is aggregated with: with one, every bootstrap resample is the same
#: runs and the interval is a point, which says nothing of the spread
MIN_SEEDS = 2


def score_matrices(
    envs: dict[str, dict[str, list[dict[str, Any]]]], references: dict[str, Reference]
) -> tuple[dict[str, np.ndarray], dict[str, float], dict[str, list[int]]]:
    """
    The normalized final scores of each learner as rliable's ``runs x tasks`` matrix.

    :param envs: ``{env: {algo: results sorted by seed}}`` of one preset (:func:`benchmarks.tables.group_results`)
    :param references: score 1 of each env
    :return: ``({algo: matrix}, {env: random's score}, {algo: the seeds used})``; tasks in the order of ``envs``;
        an algorithm that lacks a task (:func:`missing_tasks`) or has fewer than :data:`MIN_SEEDS` seeds on all of
        them (:func:`too_few_seeds`) is left out
    :raise ValueError: an env without ``random`` runs or without a reference score
    """
    randoms = {}
    for env, algos in envs.items():
        if "random" not in algos:
            raise ValueError(f"{env} has no 'random' runs to normalize by (benchmarks.compare --envs {env} --algos random)")
        if env not in references:
            raise ValueError(f"{env} has no reference score (known: {', '.join(sorted(references))})")
        randoms[env] = float(np.mean([final_score(r) for r in algos["random"]]))
    learners = sorted(
        {algo for algos in envs.values() for algo in algos if algo not in BASELINES},
        key=lambda algo: [a for algos in envs.values() for a in algos].index(algo),
    )
    matrices, seeds_used = {}, {}
    for algo in learners:
        if not all(algo in algos for algos in envs.values()):
            continue
        seeds = common_seeds(envs, algo)
        if len(seeds) < MIN_SEEDS:
            continue
        columns = []
        for env, algos in envs.items():
            by_seed = {r["run"]["seed"]: final_score(r) for r in algos[algo]}
            columns.append(normalized([by_seed[seed] for seed in seeds], randoms[env], references[env].score))
        matrices[algo], seeds_used[algo] = np.stack(columns, axis=1), seeds
    return matrices, randoms, seeds_used


def common_seeds(envs: dict[str, dict[str, list[dict[str, Any]]]], algo: str) -> list[int]:
    """The seeds an algorithm has on every task."""
    return sorted(set.intersection(*({r["run"]["seed"] for r in algos.get(algo, [])} for algos in envs.values())))


def too_few_seeds(envs: dict[str, dict[str, list[dict[str, Any]]]]) -> dict[str, list[int]]:
    """The learners that have every task but fewer than :data:`MIN_SEEDS` seeds on all of them, and those seeds."""
    learners = {algo for algos in envs.values() for algo in algos if algo not in BASELINES}
    found = {algo: common_seeds(envs, algo) for algo in sorted(learners) if algo not in missing_tasks(envs)}
    return {algo: seeds for algo, seeds in found.items() if len(seeds) < MIN_SEEDS}


def missing_tasks(envs: dict[str, dict[str, list[dict[str, Any]]]]) -> dict[str, list[str]]:
    """The learners that lack some of the tasks, and which: they are not aggregated."""
    learners = {algo for algos in envs.values() for algo in algos if algo not in BASELINES}
    missing = {algo: [env for env, algos in envs.items() if algo not in algos] for algo in sorted(learners)}
    return {algo: envs_ for algo, envs_ in missing.items() if envs_}


def _iqm(scores: np.ndarray) -> np.ndarray:
    from rliable import metrics  # lazy: rliable comes with the extra extra

    return np.array([metrics.aggregate_iqm(scores)])


def _mean(scores: np.ndarray) -> np.ndarray:
    from rliable import metrics  # lazy: rliable comes with the extra extra

    return np.array([metrics.aggregate_mean(scores)])


def _iqm_ratio(scores_x: np.ndarray, scores_y: np.ndarray) -> np.ndarray:
    from rliable import metrics  # lazy: rliable comes with the extra extra

    return np.array([metrics.aggregate_iqm(scores_x) / metrics.aggregate_iqm(scores_y)])


def _improvement(scores_x: np.ndarray, scores_y: np.ndarray) -> np.ndarray:
    from rliable import metrics  # lazy: rliable comes with the extra extra

    return np.array([metrics.probability_of_improvement(scores_x, scores_y)])


@contextmanager
def seeded_numpy(seed: int) -> Iterator[None]:
    """
    NumPy's global generator seeded with ``seed`` inside the block, and given back its state after it.

    rliable's ``StratifiedBootstrap`` draws its resamples with ``np.random.choice`` (rliable 1.2), not from the
    ``random_state`` it is handed, so only the global generator makes its intervals reproducible.
    """
    state = np.random.get_state()
    np.random.seed(seed)
    try:
        yield
    finally:
        np.random.set_state(state)


def interval(
    score_dict: dict[str, Any], func: Any, reps: int = BOOTSTRAP_REPS, seed: int = 0
) -> dict[str, tuple[float, float, float]]:
    """
    rliable's stratified bootstrap estimate of ``func`` for each entry of ``score_dict``.

    Each entry is resampled on its own from the same ``seed``, so its interval depends on its scores alone (not on
    which other entries the folder has, nor on their order).

    :param score_dict: ``{name: matrix}`` or ``{name: [matrix_x, matrix_y]}`` (runs x tasks)
    :param func: an aggregate of one matrix, or of two
    :param reps: bootstrap resamples
    :param seed: of the resampling (the numbers are reproducible)
    :return: ``{name: (estimate, low, high)}``, a :data:`CONFIDENCE` interval
    """
    from rliable import library as rly  # lazy: rliable comes with the extra extra

    estimates = {}
    for name, scores in score_dict.items():
        with seeded_numpy(seed):
            points, intervals = rly.get_interval_estimates(
                {name: scores}, func, reps=reps, confidence_interval_size=CONFIDENCE
            )
        estimates[name] = (float(points[name][0]), float(intervals[name][0][0]), float(intervals[name][1][0]))
    return estimates


def pairs(algos: Sequence[str]) -> list[tuple[str, str]]:
    """Each integer algorithm with its continuous parent (``intsac-d17`` with ``sac``), where both are there."""
    found = []
    for algo in algos:
        try:
            zoo = parse_algo(algo).zoo
        except ValueError:
            continue
        parent = CONTINUOUS_PARENT.get(zoo or "")
        if parent is not None and parent in algos:
            found.append((algo, parent))
    return found


def aggregate(
    envs: dict[str, dict[str, list[dict[str, Any]]]],
    references: dict[str, Reference] | None = None,
    reps: int = BOOTSTRAP_REPS,
) -> dict[str, Any]:
    """
    Every number of the aggregate report of one preset's results.

    :param envs: ``{env: {algo: results}}`` (:func:`benchmarks.tables.group_results`)
    :param references: score 1 of each env (default :data:`REFERENCE_SCORES`)
    :param reps: bootstrap resamples of every interval
    :return: ``tasks`` (per env and algorithm), ``aggregates`` (per algorithm), ``comparisons`` (per pair),
        ``profiles`` (per algorithm: taus, the fraction above each, its interval)
    """
    from rliable import library as rly  # lazy: rliable comes with the extra extra

    references = REFERENCE_SCORES if references is None else references
    matrices, randoms, seeds_used = score_matrices(envs, references)
    tasks = []
    for env, algos in envs.items():
        for algo, group in algos.items():
            if algo == "random":
                continue
            scores = np.array([final_score(result) for result in group])
            tasks.append(
                dict(
                    env=env,
                    algo=algo,
                    seeds=[r["run"]["seed"] for r in group],
                    mean=float(scores.mean()),
                    std=seed_std(scores) if len(scores) > 1 else None,
                    normalized=float(normalized(scores, randoms[env], references[env].score).mean()),
                    random=randoms[env],
                    reference=references[env]._asdict(),
                )
            )
    iqms, means = interval(matrices, _iqm, reps), interval(matrices, _mean, reps)
    aggregates = {algo: dict(tasks=list(envs), seeds=seeds_used[algo], iqm=iqms[algo], mean=means[algo]) for algo in matrices}
    comparisons = []
    found = pairs(list(matrices))
    if found:
        # the pair's common seeds: rliable resamples the rows of the two matrices together
        paired = {f"{x},{y}": [matrices[x][_rows(seeds_used, x, y)], matrices[y][_rows(seeds_used, y, x)]] for x, y in found}
        ratios, improvements = interval(paired, _iqm_ratio, reps), interval(paired, _improvement, reps)
        comparisons = [dict(x=x, y=y, iqm_ratio=ratios[f"{x},{y}"], improvement=improvements[f"{x},{y}"]) for x, y in found]
    profiles, profile_cis = {}, {}
    for algo, matrix in matrices.items():  # each on its own, from the same seed, as interval()
        with seeded_numpy(0):
            profile, profile_ci = rly.create_performance_profile(
                {algo: matrix}, PROFILE_TAUS, reps=reps, confidence_interval_size=CONFIDENCE
            )
        profiles[algo], profile_cis[algo] = profile[algo], profile_ci[algo]
    return dict(
        format="sb3-intsac-aggregate/1",
        last_evaluations=LAST_EVALUATIONS,
        confidence=CONFIDENCE,
        bootstrap_reps=reps,
        tasks=tasks,
        missing=missing_tasks(envs),
        too_few_seeds=too_few_seeds(envs),
        aggregates=aggregates,
        comparisons=comparisons,
        profiles={
            algo: dict(
                taus=PROFILE_TAUS.tolist(),
                fraction=profiles[algo].tolist(),
                low=profile_cis[algo][0].tolist(),
                high=profile_cis[algo][1].tolist(),
            )
            for algo in matrices
        },
    )


def _rows(seeds_used: dict[str, list[int]], algo: str, other: str) -> list[int]:
    """The rows of ``algo``'s matrix whose seeds ``other`` has too."""
    common = set(seeds_used[other])
    return [row for row, seed in enumerate(seeds_used[algo]) if seed in common]


def _ci(values: tuple[float, float, float], digits: int = 3) -> str:
    estimate, low, high = values
    return f"{estimate:.{digits}f} [{low:.{digits}f}, {high:.{digits}f}]"


def markdown(numbers: dict[str, Any]) -> str:
    """``aggregate.md`` of :func:`aggregate`'s numbers."""
    task_rows = [
        {
            "env": t["env"],
            "algorithm": t["algo"],
            "seeds": str(len(t["seeds"])),
            "final score": f"{t['mean']:.4g}" + ("" if t["std"] is None else f" ± {t['std']:.3g}"),
            "normalized": f"{t['normalized']:.3f}",
            "random": f"{t['random']:.4g}",
            "reference": f"{t['reference']['score']:.4g} ({t['reference']['budget']:.0e} steps)",
        }
        for t in numbers["tasks"]
    ]
    aggregate_rows = [
        {
            "algorithm": f"{algo} ({label(algo)})",
            "tasks": str(len(a["tasks"])),
            "seeds per task": str(len(a["seeds"])),
            "IQM [95% CI]": _ci(a["iqm"]),
            "mean [95% CI]": _ci(a["mean"]),
        }
        for algo, a in numbers["aggregates"].items()
    ]
    ratio_rows = [
        {"X": c["x"], "Y": c["y"], "IQM(X) / IQM(Y) [95% CI]": _ci(c["iqm_ratio"]), "P(X > Y) [95% CI]": _ci(c["improvement"])}
        for c in numbers["comparisons"]
    ]
    percent = round(100 * numbers["confidence"])
    text = (
        f"Final score: the mean return of a run's last {numbers['last_evaluations']} evaluations; mean ± std over "
        "seeds (ddof 1). Normalized: 0 = the mean final return of uniform random actions (this folder's `random` "
        "runs), 1 = the reference, SB3's continuous SAC as rl-baselines3-zoo published it (its budget in brackets). "
        f"Intervals: {percent}% stratified bootstrap over runs within each task ({numbers['bootstrap_reps']} "
        "resamples, rliable).\n\n" + markdown_table(task_rows, TASK_COLUMNS) + "\n\n"
        "Across the tasks (normalized scores; an algorithm over the seeds all its tasks have):\n\n"
        + (
            markdown_table(aggregate_rows, AGGREGATE_COLUMNS)
            if aggregate_rows
            else f"none yet: no algorithm has {MIN_SEEDS} seeds or more on every task."
        )
        + "\n"
    )
    for algo, envs in numbers["missing"].items():
        text += f"\n{algo} is not aggregated: it has no runs on {', '.join(envs)}.\n"
    for algo, seeds in numbers.get("too_few_seeds", {}).items():
        have = f"seed {seeds[0]}" if seeds else "no seed"
        text += f"\n{algo} is not aggregated: it has {have} on every task, an interval needs {MIN_SEEDS}.\n"
    if ratio_rows:
        text += (
            "\nEach integer algorithm against its continuous parent, over the seeds both have: the ratio of "
            "their IQMs and the probability of improvement (the probability that a run of X scores above a "
            "run of Y on a task, averaged over tasks; 0.5 = neither).\n\n" + markdown_table(ratio_rows, RATIO_COLUMNS) + "\n"
        )
    return text


def plot(numbers: dict[str, Any], path: Path, title: str) -> None:
    """``aggregate.png``: the IQMs with their intervals, the performance profiles, the probabilities of improvement."""
    import matplotlib  # lazy: matplotlib comes with the extra extra

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: matplotlib comes with the extra extra

    algos = list(numbers["aggregates"])
    figure, axes = plt.subplots(1, 3, figsize=(15, 3.8))
    iqm_axis, profile_axis, improvement_axis = axes
    for row, algo in enumerate(algos):
        colour = style(algo)[0]
        estimate, low, high = numbers["aggregates"][algo]["iqm"]
        iqm_axis.barh(row, high - low, left=low, height=0.5, color=colour, alpha=0.6)
        iqm_axis.plot([estimate, estimate], [row - 0.25, row + 0.25], color="black")
        profile = numbers["profiles"][algo]
        profile_axis.plot(profile["taus"], profile["fraction"], color=colour, label=label(algo))
        profile_axis.fill_between(profile["taus"], profile["low"], profile["high"], color=colour, alpha=0.15, linewidth=0)
    iqm_axis.set_yticks(range(len(algos)), [label(algo) for algo in algos])
    iqm_axis.set_xlabel("IQM of normalized score (95% CI)")
    profile_axis.set_xlabel(r"normalized score $\tau$")
    profile_axis.set_ylabel(r"fraction of runs with score $> \tau$")
    profile_axis.legend(fontsize=7)
    comparisons = numbers["comparisons"]
    for row, comparison in enumerate(comparisons):
        estimate, low, high = comparison["improvement"]
        improvement_axis.barh(row, high - low, left=low, height=0.5, color=style(comparison["x"])[0], alpha=0.6)
        improvement_axis.plot([estimate, estimate], [row - 0.25, row + 0.25], color="black")
    improvement_axis.axvline(0.5, color="gray", linestyle="--")
    improvement_axis.set_yticks(range(len(comparisons)), [f"{c['x']} > {c['y']}" for c in comparisons])
    improvement_axis.set_xlabel("P(X > Y) (95% CI)")
    improvement_axis.set_xlim(0, 1)
    for axis in axes:
        axis.grid(alpha=0.3)
    figure.suptitle(title)
    figure.tight_layout()
    with atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=110, format="png")
    plt.close(figure)


def write_aggregate(
    results_dirs: Sequence[Path], dest: Path | None = None, reps: int = BOOTSTRAP_REPS, envs: Sequence[str] | None = None
) -> str:
    """
    Write ``aggregate.md``, ``aggregate.json`` and ``<preset>-aggregate.png`` of a results folder (or several read
    as one).

    :param envs: the tasks to aggregate over (default: all the folders hold)

    :return: the markdown
    :raise ValueError: no valid result, several folders without ``dest``, a task without ``random`` runs or a
        reference score
    """
    dest, results = read_for_writing(results_dirs, dest)
    sections, numbers_by_preset = [], {}
    if envs is not None:
        unknown = sorted(set(envs) - {result["run"]["env"] for result in results})
        if unknown:
            raise ValueError(f"--envs: no results for {', '.join(unknown)}")
        results = [result for result in results if result["run"]["env"] in envs]
    for preset, tasks in group_results(results).items():
        numbers = aggregate(tasks, reps=reps)
        numbers_by_preset[preset] = numbers
        sections.append(f"### {preset}: aggregated over {len(tasks)} tasks\n\n" + markdown(numbers))
        if numbers["aggregates"]:
            plot(numbers, dest / f"{preset}-aggregate.png", f"{preset}: normalized scores over {len(tasks)} tasks")
    text = "\n".join(sections)
    write_text_atomic(dest / "aggregate.md", text)
    write_text_atomic(dest / "aggregate.json", json.dumps(numbers_by_preset, indent=1) + "\n")
    return text


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.aggregate``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.aggregate", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_results_arguments(parser)
    parser.add_argument("--envs", nargs="+", help="the tasks to aggregate over (default: all the folders hold)")
    parser.add_argument(
        "--reps", type=int, default=BOOTSTRAP_REPS, help=f"bootstrap resamples of every interval (default {BOOTSTRAP_REPS})"
    )
    args = parser.parse_args(argv)
    if args.reps < 100:
        parser.error(f"--reps must be at least 100, not {args.reps}")
    try:
        print(write_aggregate(args.results_dirs, args.dest, args.reps, args.envs))
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()

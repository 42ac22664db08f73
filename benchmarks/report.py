"""
Figures, table and CSV of a ``benchmarks.compare`` results folder, or of several taken together.

    python -m benchmarks.report RESULTS_DIR
    python -m benchmarks.report docs/benchmarks/bullet-1e5 docs/benchmarks/hopper-d9-gr8 --dest OUT

writes into ``RESULTS_DIR`` (or ``--dest``, which several folders need):

* ``<preset>.png``, one per preset found: one panel per env, x = env steps, y = evaluation return, solid line =
  mean over seeds, shaded = its 95% confidence interval (Student's t over seeds); the baselines that do not learn
  (uniform random actions, OpenDSS's controllers, the oracle) as horizontal lines;
* ``<preset>-vs-dss.png``, for the envs with ``dss`` results (PowerGym): the same curves as the daily cost relative
  to OpenDSS's controllers (``return / dss's mean return``: 1 is ``dss``, lower is better), on an axis zoomed to
  where the learners and ``dss`` differ, uniform random named in the legend with its value when off the axis;
* ``table.md``: per env and algorithm the final return (mean ± std over seeds, ``ddof=1``, and the interquartile mean),
  integer SAC against its baseline (continuous SAC, else PPO; a Gumbel-Rao variant ``...-gr<R>`` against the
  same algorithm with plain STGS): the ratio integer / baseline where both mean final returns are positive, else
  the difference integer - baseline, with a 95% bootstrap confidence interval over seeds,
  the budget, the update-to-data ratio, and the wall-clock time per run;
* ``curves.csv``: every learning curve, one row per (run, evaluation);
* in ``table.md`` too, the area under the learning curve (the mean return over training) per learner, compared
  the same way;
* in ``table.md`` too, for an env with both ``random`` and ``dss`` results (PowerGym), the time to a good
  policy: per learner the env steps and wall-clock minutes until a run's evaluation first reaches (a) halfway
  from uniform random actions to OpenDSS's controllers and (b) OpenDSS's controllers (their mean final
  returns), as the median over seeds, where a seed that never reaches it counts as never (so the median is
  "not reached" when half of the seeds or more never got there);
* in ``table.md`` too, for an env with ``random`` and ``oracle`` results (PowerGym), the normalized score of every
  other algorithm: 0 = uniform random, 1 = the oracle (:func:`normalized_ci`);
* in ``table.md`` too, for an env whose evaluations recorded PowerGym's reward terms, where the cost of a day
  goes at the final evaluation: per algorithm the mean over seeds of ``vol_reward`` (voltage violations),
  ``ctrl_reward`` (capacitor switches, tap changes, battery use) and the rest of the return, which is the power
  loss term ``-power_w * power_loss_ratio`` (PowerGym's reward is the sum of the three).

Invalid result files (unfinished, corrupt) are left out and named on stderr. Several folders are read as one
(for a comparison whose runs were written into different folders, such as a variant ``...-gr<R>`` and its STGS
twin); a run (env, algorithm, seed) that two of them hold is refused, naming both files, rather than one of them
taken.
"""

import argparse
import csv
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.runner.algos import BASELINES, critic_input_twin, gumbel_rao_twin, parse_algo
from benchmarks.runner.results import atomic_path, write_text_atomic
from benchmarks.runner.statistics import (
    BOOTSTRAP_SAMPLES,
    bootstrap_ci,
    curve_area,
    extended_with_schedules,
    final_returns,
    interquartile_mean,
    mean_curve,
    normalized_ci,
    ratio_or_difference,
    seed_std,
)
from benchmarks.runner.tables import add_results_arguments, group_results, label, read_for_writing, style
from sb3_intsac.family import CONTINUOUS_PARENT

COLUMNS = (
    "env",
    "algorithm",
    "steps",
    "UTD",
    "seeds",
    "final return",
    "IQM",
    "vs",
    "ratio or difference [95% CI]",
    "wall-clock per run",
)
NORMALIZED_COLUMNS = ("env", "algorithm", "seeds", "final return", "normalized score [95% CI]")
AUC_COLUMNS = ("env", "algorithm", "steps", "seeds", "mean return over training", "vs", "ratio or difference [95% CI]")
TERM_COLUMNS = (
    "env",
    "algorithm",
    "seeds",
    "final return",
    "voltage violations (vol_reward)",
    "control (ctrl_reward)",
    "power losses (the rest)",
)
TERMS = ("vol_reward", "ctrl_reward")  # PowerGym's reward terms, as its env's info names them
TIME_COLUMNS = ("env", "algorithm", "target", "target return", "seeds that reach it", "median env steps", "median wall-clock")


# ---------------------------------------------------------------------------------------------------------------
# Statistics


def comparison(algo: str, groups: dict[str, list[dict[str, Any]]]) -> tuple[str, str] | None:
    """
    The baseline an integer algorithm ``algo`` is compared with, and how.

    :param algo: an algorithm of the env
    :param groups: the env's results by algorithm
    :return: ``(baseline, "ratio" | "difference")``, or None when ``algo`` is not an integer algorithm or has no
        baseline: for a Gumbel-Rao variant ``...-gr<R>`` its plain STGS twin if there, for a categorical variant
        ``...-cat`` its ordinal twin ``...-ord`` or the plain name if there (for ``...-catx``, the expectation step,
        its straight-through twin ``...-cat``), else its continuous parent (``sac`` for
        ``intsac-*``, ``tqc`` for ``inttqc-*``, ``crossq`` for ``intcrossq-*``), else PPO; a ratio where both mean
        final returns are positive, else a difference (:func:`~benchmarks.runner.statistics.ratio_or_difference`)
    """
    try:
        zoo = parse_algo(algo).zoo
    except ValueError:  # a folder of some other runner
        return None
    if zoo not in CONTINUOUS_PARENT:
        return None
    rao_twin = gumbel_rao_twin(algo)
    candidates = ([rao_twin[0]] if rao_twin else []) + list(critic_input_twin(algo) or ()) + [CONTINUOUS_PARENT[zoo]]
    for baseline in [*candidates, "ppo"]:
        if baseline in groups:
            return baseline, ratio_or_difference(final_returns(groups[algo]), final_returns(groups[baseline]))
    return None


# ---------------------------------------------------------------------------------------------------------------
# Grouping


# ---------------------------------------------------------------------------------------------------------------
# Outputs


def plot(envs: dict[str, dict[str, list[dict[str, Any]]]], path: Path, title: str, relative: bool = False) -> None:
    """
    One figure, one panel per env (see the module docstring), saved as PNG.

    :param envs: ``{env: {algo: results}}`` of one preset
    :param path: the PNG file
    :param title: the figure's title
    :param relative: plot the daily cost relative to OpenDSS's controllers, ``return / mean return of dss`` (1 =
        ``dss``, lower is better), on an axis zoomed to the learners and the references near 1 (those beyond it named
        in the legend with their value); only the envs with ``dss`` results
    """
    import matplotlib  # lazy: matplotlib comes with the extra extra

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # lazy: matplotlib comes with the extra extra

    if relative:
        envs = {env: algos for env, algos in envs.items() if "dss" in algos}
    n_columns = min(len(envs), 4)
    n_rows = -(-len(envs) // n_columns)
    width = max(4.2 * n_columns, 6.0)  # a single panel still has room for the figure's title
    figure, axes = plt.subplots(n_rows, n_columns, figsize=(width, 3.4 * n_rows), squeeze=False)
    for axis, (env, algos) in zip(axes.flat, envs.items()):
        learned_steps = [p["timesteps"] for g in algos.values() for r in g for p in r["curve"] if len(r["curve"]) > 1]
        scale = final_returns(algos["dss"]).mean() if relative else 1.0  # a negative return: cost / dss's cost
        top = 0.0
        for algo, group in algos.items():
            colour, line = style(algo)
            name = f"{label(algo)} ({len(group)})"
            steps, mean, half_width = mean_curve(group)
            mean, half_width = mean / scale, half_width / abs(scale)
            if len(steps) == 1 and steps[0] == 0:  # a baseline that does not learn: a horizontal line
                if relative and mean[0] > 3:
                    axis.plot([], [], color=colour, linestyle=line, label=f"{name}: {mean[0]:.3g}, off the axis")
                    continue
                axis.axhline(mean[0], color=colour, linestyle=line, label=name)
                top = max(top, mean[0])
                continue
            axis.plot(steps, mean, color=colour, linestyle=line, label=name)
            axis.fill_between(steps, mean - half_width, mean + half_width, color=colour, alpha=0.2, linewidth=0)
            top = max(top, mean[-1] + half_width[-1])
        if learned_steps:
            axis.set_xlim(0, max(learned_steps))
        if relative:
            axis.set_ylim(0, min(max(1.5, 1.3 * top), 5.0))
        axis.set_title(env)
        axis.set_xlabel("env steps")
        axis.set_ylabel("daily cost / OpenDSS's (lower is better)" if relative else "evaluation return")
        axis.grid(alpha=0.3)
        axis.legend(fontsize=7, title="(seeds)", title_fontsize=7)
    for axis in list(axes.flat)[len(envs) :]:
        axis.set_visible(False)
    figure.suptitle(title)
    figure.tight_layout()
    path.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(path) as tmp:
        figure.savefig(tmp, dpi=110, format="png")
    plt.close(figure)


def table_rows(envs: dict[str, dict[str, list[dict[str, Any]]]]) -> list[dict[str, str]]:
    """The rows of one preset's table (see :data:`COLUMNS`), as strings."""
    rows = []
    for env, algos in envs.items():
        for algo, group in algos.items():
            returns = final_returns(group)
            steps = sorted({r["curve"][-1]["timesteps"] for r in group})
            utd = {(r["hyperparams"].get("update_to_data"), r["hyperparams"].get("entry_update_to_data")) for r in group}
            versus, compared = "", ""
            found = comparison(algo, algos)
            if found is not None:
                baseline, statistic = found
                estimate, low, high = bootstrap_ci(returns, final_returns(algos[baseline]), statistic)
                versus = baseline
                compared = (
                    f"ratio {estimate:.3f} [{low:.3f}, {high:.3f}]"
                    if statistic == "ratio"
                    else f"difference {estimate:+.4g} [{low:+.4g}, {high:+.4g}]"
                )
            wall = np.array([r["wall_time"] for r in group]) / 60
            rows.append(
                {
                    "env": env,
                    "algorithm": algo,
                    "steps": ("-" if steps == [0] else "/".join(str(s) for s in steps))
                    + (" (extended)" if any(extended_with_schedules(r) for r in group) else ""),
                    "UTD": _format_utd(utd),
                    "seeds": str(len(group)),
                    "final return": f"{returns.mean():.4g} ± {seed_std(returns):.3g}",
                    "IQM": f"{interquartile_mean(returns):.4g}",
                    "vs": versus,
                    "ratio or difference [95% CI]": compared,
                    "wall-clock per run": f"{wall.mean():.1f} min",
                }
            )
    return rows


def area_rows(envs: dict[str, dict[str, list[dict[str, Any]]]]) -> list[dict[str, str]]:
    """
    The rows of the area-under-the-curve table (:data:`AUC_COLUMNS`): per learner the mean over seeds of
    :func:`curve_area`, and integer SAC against the baseline of :func:`comparison` (a ratio where both
    mean areas are positive, else the difference) with its bootstrap interval.
    """
    rows = []
    for env, algos in envs.items():
        for algo, group in algos.items():
            if algo in BASELINES:
                continue
            areas = np.array([curve_area(result) for result in group])
            versus, compared = "", ""
            found = comparison(algo, algos)
            if found is not None:
                baseline = found[0]
                baseline_areas = np.array([curve_area(result) for result in algos[baseline]])
                statistic = ratio_or_difference(areas, baseline_areas)
                estimate, low, high = bootstrap_ci(areas, baseline_areas, statistic)
                versus = baseline
                compared = (
                    f"ratio {estimate:.3f} [{low:.3f}, {high:.3f}]"
                    if statistic == "ratio"
                    else f"difference {estimate:+.4g} [{low:+.4g}, {high:+.4g}]"
                )
            steps = sorted({r["curve"][-1]["timesteps"] for r in group})
            rows.append(
                {
                    "env": env,
                    "algorithm": algo,
                    "steps": "/".join(str(s) for s in steps),
                    "seeds": str(len(group)),
                    "mean return over training": f"{areas.mean():.4g} ± {seed_std(areas):.3g}",
                    "vs": versus,
                    "ratio or difference [95% CI]": compared,
                }
            )
    return rows


def first_reached(result: dict[str, Any], target: float) -> dict[str, Any] | None:
    """The first evaluation of a run whose mean return is at least ``target`` (None if none is)."""
    return next((point for point in result["curve"] if point["mean"] >= target), None)


def _median_or_never(values: list[float | None]) -> float | None:
    """The median, a missing value counting as larger than every other; None when the median is missing."""
    ordered = sorted(values, key=lambda value: (value is None, value or 0.0))
    middle = ordered[(len(ordered) - 1) // 2], ordered[len(ordered) // 2]
    return None if None in middle else (middle[0] + middle[1]) / 2  # type: ignore[operator]


def normalized_rows(envs: dict[str, dict[str, list[dict[str, Any]]]]) -> list[dict[str, str]]:
    """The rows of the normalized-score table (:data:`NORMALIZED_COLUMNS`): for an env with ``random`` and
    ``oracle`` results, every other algorithm's final return on the scale 0 = random, 1 = oracle."""
    rows = []
    for env, algos in envs.items():
        if "random" not in algos or "oracle" not in algos:
            continue
        floor, ceiling = final_returns(algos["random"]), final_returns(algos["oracle"])
        for algo, group in algos.items():
            if algo in ("random", "oracle"):
                continue
            estimate, low, high = normalized_ci(final_returns(group), floor, ceiling)
            rows.append(
                {
                    "env": env,
                    "algorithm": algo,
                    "seeds": str(len(group)),
                    "final return": f"{final_returns(group).mean():.4g}",
                    "normalized score [95% CI]": f"{estimate:.3f} [{low:.3f}, {high:.3f}]",
                }
            )
    return rows


def time_to_target_rows(envs: dict[str, dict[str, list[dict[str, Any]]]]) -> list[dict[str, str]]:
    """The rows of the time-to-a-good-policy table (see the module docstring and :data:`TIME_COLUMNS`)."""
    rows = []
    for env, algos in envs.items():
        if "random" not in algos or "dss" not in algos:
            continue
        random_return, dss_return = final_returns(algos["random"]).mean(), final_returns(algos["dss"]).mean()
        targets = (("halfway random to dss", (random_return + dss_return) / 2), ("dss", dss_return))
        for algo, group in algos.items():
            if algo in BASELINES:
                continue
            for name, target in targets:
                points = [first_reached(result, target) for result in group]
                steps = _median_or_never([None if p is None else p["timesteps"] for p in points])
                wall = _median_or_never([None if p is None else p["wall"] / 60 for p in points])
                rows.append(
                    {
                        "env": env,
                        "algorithm": algo,
                        "target": name,
                        "target return": f"{target:.4g}",
                        "seeds that reach it": f"{sum(p is not None for p in points)}/{len(points)}",
                        "median env steps": "not reached" if steps is None else f"{steps:.0f}",
                        "median wall-clock": "not reached" if wall is None else f"{wall:.1f} min",
                    }
                )
    return rows


def term_rows(envs: dict[str, dict[str, list[dict[str, Any]]]]) -> list[dict[str, str]]:
    """
    The rows of the reward-terms table (:data:`TERM_COLUMNS`): per env and algorithm whose every run's final
    evaluation recorded :data:`TERMS`, the mean ± std over seeds of each term and of the rest of the return.
    """
    rows = []
    for env, algos in envs.items():
        for algo, group in algos.items():
            finals = [result["curve"][-1] for result in group]
            if not all(set(TERMS) <= set(point.get("terms", {})) for point in finals):
                continue
            terms = np.array([[point["terms"][term] for term in TERMS] for point in finals])
            returns = final_returns(group)
            cells = [f"{values.mean():.3g} ± {seed_std(values):.2g}" for values in (*terms.T, returns - terms.sum(axis=1))]
            rows.append(
                {
                    "env": env,
                    "algorithm": algo,
                    "seeds": str(len(group)),
                    "final return": f"{returns.mean():.4g}",
                    **dict(zip(TERM_COLUMNS[4:], cells)),
                }
            )
    return rows


def _format_utd(values: set[tuple[Any, Any]]) -> str:
    if values == {(None, None)}:
        return "-"
    texts = set()
    for used, entry in values:
        text = f"{used:g}"
        if entry is not None and used is not None and used != entry:
            text += f" (entry {entry:g})"
        texts.add(text)
    return ", ".join(sorted(texts))


def markdown_table(rows: list[dict[str, str]], columns: tuple[str, ...] = COLUMNS) -> str:
    """``rows`` as a markdown table with the ``columns`` header."""
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(row[column] for column in columns) + " |" for row in rows]
    return "\n".join(lines)


def parse_table(text: str, columns: tuple[str, ...] = COLUMNS) -> list[dict[str, str]]:
    """
    Read back the rows of the markdown tables in ``text`` whose header is ``columns`` (the inverse of
    :func:`markdown_table`).

    :param text: markdown holding tables whose first row is the header
    :param columns: the header of the tables to read (default: the results table's)
    :return: one dict per row, header cell -> cell text
    """
    rows, header = [], None
    for line in text.splitlines():
        if not line.startswith("|"):
            header = None
            continue
        cells = [cell.strip() for cell in line.strip().strip("|").split("|")]
        if header is None:
            header = cells
        elif tuple(header) == tuple(columns) and not all(set(cell) <= set("-:") for cell in cells):
            rows.append(dict(zip(header, cells)))
    return rows


def write_csv(results: list[dict[str, Any]], path: Path) -> None:
    """Every learning curve, one row per (run, evaluation); written to a temporary file, then renamed."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["preset", "env", "algo", "seed", "timesteps", "mean_return", "std_return", "wall_time_s"])
        for result in sorted(
            results, key=lambda r: (r.get("preset", ""), r["run"]["env"], r["run"]["algo"], r["run"]["seed"])
        ):
            run = result["run"]
            for point in result["curve"]:
                writer.writerow(
                    [
                        result.get("preset", ""),
                        run["env"],
                        run["algo"],
                        run["seed"],
                        point["timesteps"],
                        repr(point["mean"]),
                        repr(point["std"]),
                        f"{point['wall']:.2f}",
                    ]
                )


def write_report(results_dirs: Path | Sequence[Path], dest: Path | None = None) -> str:
    """
    Write the figures, ``table.md`` and ``curves.csv`` of a results folder, or of several read as one.

    :param results_dirs: the folder ``benchmarks.compare`` wrote, or several (:func:`benchmarks.runner.tables.read_folders`)
    :param dest: where to write (default: the one folder; several folders need it)
    :return: the markdown of ``table.md``
    :raise ValueError: when the folders hold no valid result, hold the same run twice, or are several without
        ``dest``
    """
    dest, results = read_for_writing(results_dirs, dest)
    sections = []
    for preset, envs in group_results(results).items():
        plot(envs, dest / f"{preset}.png", f"{preset}: evaluation return (mean over seeds, 95% CI)")
        if any("dss" in algos and final_returns(algos["dss"]).mean() < 0 for algos in envs.values()):
            plot(
                envs,
                dest / f"{preset}-vs-dss.png",
                f"{preset}: daily cost relative to OpenDSS's controllers (mean over seeds, 95% CI)",
                relative=True,
            )
        episodes = sorted({r["run"]["eval_episodes"] for algos in envs.values() for g in algos.values() for r in g})
        sections.append(
            f"### {preset}\n\nFinal return: the last evaluation of each run (deterministic policy, "
            f"{'/'.join(map(str, episodes))} episodes on a separate env), mean ± std over seeds (ddof 1); IQM: interquartile "
            'mean over seeds. Steps: env steps of the run (the reference experiments ran about 1e6; "extended": '
            "some run was extended to it from a smaller budget, its schedules restarting part-way, so it is not "
            "one run of that budget). UTD: gradient "
            "steps per env step of the SAC variants. 95% CI: percentile bootstrap over seeds "
            f"({BOOTSTRAP_SAMPLES} resamples).\n\n" + markdown_table(table_rows(envs)) + "\n"
        )
        sections.append(
            f"#### {preset}: area under the learning curve\n\nThe mean evaluation return over training (the "
            "trapezoid area under a run's curve from its first evaluation to its last, per env step), mean ± std "
            "over seeds; a slower start lowers it even where the final return catches up. Against the same "
            "baseline as above, with a 95% bootstrap interval.\n\n" + markdown_table(area_rows(envs), AUC_COLUMNS) + "\n"
        )
        time_rows = time_to_target_rows(envs)
        if time_rows:
            sections.append(
                f"#### {preset}: time to a good policy\n\nThe first evaluation of a run at or above the target (the "
                "mean final return of `dss`, or halfway from `random` to it); median over seeds, a seed that never "
                "gets there counting as never. Wall-clock: since the run started, evaluations included.\n\n"
                + markdown_table(time_rows, TIME_COLUMNS)
                + "\n"
            )
        normalized = normalized_rows(envs)
        if normalized:
            sections.append(
                f"#### {preset}: normalized score\n\nThe final return on the scale 0 = uniform random actions (`random`), "
                "1 = the upper reference (`oracle`: a search of each hour's action with the simulator as its model, "
                "which sees the hour ahead; `sb3_intsac.envs.powergym.oracle`), from the means over seeds; 95% "
                "percentile bootstrap over the seeds of all three.\n\n" + markdown_table(normalized, NORMALIZED_COLUMNS) + "\n"
            )
        rows = term_rows(envs)
        if rows:
            sections.append(
                f"#### {preset}: where the cost goes\n\nThe reward's terms at the final evaluation (each a sum over "
                "the day, averaged over the evaluation's episodes), mean ± std over seeds (ddof 1); the power losses are the "
                "rest of the return (`-power_w * power_loss_ratio`).\n\n" + markdown_table(rows, TERM_COLUMNS) + "\n"
            )
    text = "\n".join(sections)
    write_text_atomic(dest / "table.md", text)
    write_csv(results, dest / "curves.csv")
    return text


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.report``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.report", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add_results_arguments(parser)
    args = parser.parse_args(argv)
    try:
        print(write_report(args.results_dirs, args.dest))
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)


if __name__ == "__main__":
    main()

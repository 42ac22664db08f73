"""
Compare ``benchmarks.compare`` results folders that differ in one setting (an env setting ``--env-kwargs``, or
the entry: ``--params``, ``--entry``): the same envs, algorithms and seeds, run once per variant, each variant in
its own folder.

    python -m benchmarks.variants "no limit=results/taps" "2 taps/h=results/taps2" --out results/tap_rate

The first ``LABEL=FOLDER`` is the reference. Writes into ``--out``:

* ``table.md``: per env and algorithm, one row per variant: the final return (the last evaluation of each run,
  mean ± std over seeds), its difference from the reference with a 95% percentile bootstrap interval over seeds,
  the mean return over training (the area under the learning curve per env step, ``benchmarks.report``), and
  each term of the last evaluation (``--terms``; default: every term all the variants recorded, see
  ``benchmarks.compare``: the per-episode sum of a numeric ``info`` entry, averaged over the evaluation's
  episodes), mean ± std over seeds;
* ``variants.csv``: one row per (env, algorithm, variant, seed) with the final return and the terms.

An env and algorithm pair is compared where every variant has it; invalid result files are left out and named on
stderr, as in ``benchmarks.report``.
"""

import argparse
import csv
import sys
from pathlib import Path
from typing import Any

import numpy as np

from benchmarks.report import markdown_table
from benchmarks.runner.results import atomic_path, read_results, write_text_atomic
from benchmarks.runner.statistics import BOOTSTRAP_SAMPLES, bootstrap_ci, curve_area, final_returns, seed_std

# Groups of results: {env: {algo: {variant label: [results by seed]}}}
Grouped = dict[str, dict[str, dict[str, list[dict[str, Any]]]]]


def variant(text: str) -> tuple[str, Path]:
    """One ``LABEL=FOLDER`` argument."""
    label, equals, folder = text.partition("=")
    if not equals or not label or not folder:
        raise argparse.ArgumentTypeError(f"expected LABEL=FOLDER, got {text!r}")
    return label, Path(folder)


def group_variants(variants: list[tuple[str, Path]]) -> Grouped:
    """
    The results of each variant's folder, grouped by env and algorithm, only where every variant has results.

    :param variants: ``(label, folder)`` pairs, the reference first
    :return: ``{env: {algo: {label: [results sorted by seed]}}}``, in the order envs and algorithms first appear
    :raise ValueError: when a folder holds no valid result, or no env and algorithm is in every folder
    """
    grouped: Grouped = {}
    for label, folder in variants:
        results, problems = read_results(folder)
        for problem in problems:
            print(f"left out: {problem}", file=sys.stderr)
        if not results:
            raise ValueError(f"no finished result file under {folder} (variant {label!r})")
        for result in sorted(results, key=lambda r: r["run"]["seed"]):
            run = result["run"]
            grouped.setdefault(run["env"], {}).setdefault(run["algo"], {}).setdefault(label, []).append(result)
    labels = [label for label, _ in variants]
    common = {
        env: {
            algo: {label: by_label[label] for label in labels}
            for algo, by_label in algos.items()
            if set(by_label) == set(labels)
        }
        for env, algos in grouped.items()
    }
    common = {env: algos for env, algos in common.items() if algos}
    if not common:
        raise ValueError("no env and algorithm has results in every variant's folder")
    return common


def final_terms(results: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Per term that every run's last evaluation recorded, its values, one per run."""
    terms = [result["curve"][-1].get("terms", {}) for result in results]
    keys = set.intersection(*(set(found) for found in terms))
    return {key: np.array([found[key] for found in terms], dtype=float) for key in sorted(keys)}


def _mean_std(values: np.ndarray) -> str:
    return f"{values.mean():.3f} ± {seed_std(values):.3f}"


def table(grouped: Grouped, terms: list[str] | None) -> tuple[str, list[str]]:
    """
    The markdown of ``table.md`` and the terms it shows.

    :param grouped: :func:`group_variants`'s result
    :param terms: the terms to show, None for every term all the runs recorded
    :raise ValueError: for a term of ``terms`` that some run did not record
    """
    recorded = set.intersection(
        *(
            set(final_terms(results))
            for algos in grouped.values()
            for by_label in algos.values()
            for results in by_label.values()
        )
    )
    if terms is None:
        terms = sorted(recorded)
    missing = [term for term in terms if term not in recorded]
    if missing:
        raise ValueError(f"terms {missing} are not recorded by every run (recorded by all: {sorted(recorded)})")
    columns = (
        "env",
        "algorithm",
        "variant",
        "seeds",
        "steps",
        "final return",
        "difference [95% CI]",
        "mean return over training",
        *terms,
    )
    rows = []
    for env, algos in grouped.items():
        for algo, by_label in algos.items():
            reference = final_returns(next(iter(by_label.values())))
            for index, (label, results) in enumerate(by_label.items()):
                returns, found = final_returns(results), final_terms(results)
                if index == 0:
                    difference = "(reference)"
                else:
                    estimate, low, high = bootstrap_ci(returns, reference, "difference")
                    difference = f"{estimate:+.3f} [{low:+.3f}, {high:+.3f}]"
                steps = "/".join(sorted({str(result["run"]["timesteps"]) for result in results}))
                areas = np.array([curve_area(result) for result in results])
                rows.append(
                    {
                        "env": env,
                        "algorithm": algo,
                        "variant": label,
                        "seeds": str(len(results)),
                        "steps": steps,
                        "final return": _mean_std(returns),
                        "difference [95% CI]": difference,
                        "mean return over training": _mean_std(areas),
                        **{term: _mean_std(found[term]) for term in terms},
                    }
                )
    text = (
        "Final return: the last evaluation of each run, mean ± std over seeds; difference: from the first "
        f"variant, with a 95% percentile bootstrap interval over seeds ({BOOTSTRAP_SAMPLES} resamples). Mean "
        "return over training: the area under each run's learning curve per env step, mean ± std over seeds. Terms: "
        "the per-episode sum of the env's info entry at the last evaluation, mean ± std over seeds.\n\n"
        + markdown_table(rows, columns)
        + "\n"
    )
    return text, terms


def write_csv(grouped: Grouped, terms: list[str], path: Path) -> None:
    """One row per (env, algorithm, variant, seed): the final return and the terms; written atomically."""
    with atomic_path(path) as tmp, open(tmp, "w", newline="") as file:
        writer = csv.writer(file)
        writer.writerow(["env", "algo", "variant", "seed", "timesteps", "final_return", *terms])
        for env, algos in grouped.items():
            for algo, by_label in algos.items():
                for label, results in by_label.items():
                    for result in results:
                        last = result["curve"][-1]
                        writer.writerow(
                            [
                                env,
                                algo,
                                label,
                                result["run"]["seed"],
                                last["timesteps"],
                                repr(last["mean"]),
                                *(repr(last["terms"][term]) for term in terms),
                            ]
                        )


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.variants``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.variants", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument(
        "variants",
        type=variant,
        nargs="+",
        metavar="LABEL=FOLDER",
        help="a variant's label and its results folder; the first is the reference",
    )
    parser.add_argument("--terms", nargs="+", help="the info terms to show (default: every term all runs recorded)")
    parser.add_argument("--out", type=Path, required=True, help="where table.md and variants.csv go")
    args = parser.parse_args(argv)
    labels = [label for label, _ in args.variants]
    if len(args.variants) < 2 or len(set(labels)) < len(labels):
        parser.error("give at least two variants, with different labels")
    try:
        grouped = group_variants(args.variants)
        text, terms = table(grouped, args.terms)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    write_text_atomic(args.out / "table.md", text)
    write_csv(grouped, terms, args.out / "variants.csv")
    print(text)


if __name__ == "__main__":
    main()

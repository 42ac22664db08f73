"""
Result files as the tables and figures show them: read from one or several folders, grouped by preset, env and
algorithm in a stable order, and each algorithm's legend name and line style.
"""

import argparse
import sys
from collections import defaultdict
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

from benchmarks.runner.algos import PRESETS, gumbel_rao_twin, parse_algo
from benchmarks.runner.results import read_results, result_path
from sb3_intsac.family import ALGORITHMS

STYLE = {  # algorithm: (colour, line style)
    "sac": ("tab:blue", "-"),
    "intsac-d9": ("tab:orange", "-"),
    "intsac-d17": ("tab:green", "-"),
    "intsac": ("tab:green", "-"),
    "tqc": ("tab:purple", "--"),
    "inttqc": ("tab:purple", "-"),
    "inttqc-d17": ("tab:purple", "-"),
    "crossq": ("tab:brown", "--"),
    "intcrossq": ("tab:brown", "-"),
    "intcrossq-d17": ("tab:brown", "-"),
    "intsac-ord": ("tab:green", "-"),
    "intsac-cat": ("tab:olive", "-"),
    "ppo": ("tab:red", "-"),
    "dqn": ("tab:pink", "-"),
    "random": ("tab:gray", "--"),
    "dss": ("black", ":"),
    "oracle": ("tab:purple", "-."),
}


LABELS = {
    "random": "uniform random",
    "dss": "OpenDSS controllers",
    "oracle": "oracle (search, sees the hour ahead)",
    "ppo": "PPO",
    "dqn": "DQN",
    **{name: spec.label for name, spec in ALGORITHMS.items()},
    **{spec.parent: spec.parent_label for spec in ALGORITHMS.values()},
}


def label(algo: str) -> str:
    """The legend's name of a benchmark algorithm, e.g. ``integer SAC d17, Gumbel-Rao R=8`` for ``intsac-d17-gr8``."""
    if algo in LABELS:
        return LABELS[algo]
    try:
        parsed = parse_algo(algo)
    except ValueError:  # a folder of some other runner: its own name
        return algo
    name = LABELS.get(parsed.zoo or algo, algo) + (f" d{parsed.n_bins}" if parsed.n_bins else "")
    name += f", Gumbel-Rao R={parsed.gumbel_rao_samples}" if parsed.gumbel_rao_samples else ""
    if parsed.categorical_expectation:
        return name + ", categorical, expectation step"
    return name + ("" if parsed.categorical is None else ", categorical" if parsed.categorical else ", ordinal")


def style(algo: str) -> tuple[str | None, str]:
    """``(colour, line style)`` of an algorithm: a Gumbel-Rao variant has its STGS twin's colour, dash-dotted."""
    twin = gumbel_rao_twin(algo)
    if twin is not None:
        return STYLE.get(twin[0], (None, "-"))[0], "-."
    return STYLE.get(algo, (None, "-"))


def group_results(results: list[dict[str, Any]]) -> dict[str, dict[str, dict[str, list[dict[str, Any]]]]]:
    """``{preset: {env: {algo: [results sorted by seed]}}}``; envs in the preset's order, algorithms in :data:`STYLE`'s."""
    grouped: dict = defaultdict(lambda: defaultdict(lambda: defaultdict(list)))
    for result in sorted(results, key=lambda r: r["run"]["seed"]):
        run = result["run"]
        grouped[result.get("preset", "results")][run["env"]][run["algo"]].append(result)
    order = list(STYLE)

    def algo_key(item: tuple[str, Any]) -> tuple[int, str]:  # a Gumbel-Rao variant right after its twin
        twin = (gumbel_rao_twin(item[0]) or (item[0],))[0]
        return (order.index(twin) if twin in order else len(order), item[0])

    def env_key(preset: str) -> Callable[[tuple[str, Any]], tuple[int, str]]:
        known = [env for group in PRESETS[preset].groups for env in group.envs] if preset in PRESETS else []
        return lambda item: (known.index(item[0]) if item[0] in known else len(known), item[0])

    return {
        preset: {env: dict(sorted(algos.items(), key=algo_key)) for env, algos in sorted(envs.items(), key=env_key(preset))}
        for preset, envs in grouped.items()
    }


def read_folders(results_dirs: Sequence[Path]) -> tuple[list[dict[str, Any]], list[str]]:
    """
    The valid result files of several results folders, read as one.

    :param results_dirs: folders ``benchmarks.compare`` wrote
    :return: the results and one message per invalid file (:func:`benchmarks._results.read_results`)
    :raise ValueError: when two folders hold the same run (env, algorithm, seed), naming both files
    """
    results, problems = [], []
    where: dict[tuple[str, str, int], Path] = {}
    for results_dir in results_dirs:
        found, invalid = read_results(results_dir)
        problems += invalid
        for result in found:
            run = result["run"]
            key = (run["env"], run["algo"], run["seed"])
            path = result_path(results_dir, *key)
            if key in where:
                raise ValueError(
                    f"{where[key]} and {path} are the same run ({key[0]} {key[1]} seed {key[2]}): "
                    "report the folders apart, or move one of the two out"
                )
            where[key] = path
            results.append(result)
    return results, problems


def read_for_writing(results_dirs: Path | Sequence[Path], dest: Path | None = None) -> tuple[Path, list[dict[str, Any]]]:
    """
    What a tool that writes beside results folders (``benchmarks.report``, ``benchmarks.aggregate``) reads: the
    destination and the folders' valid results; the invalid files are named on stderr, and the destination is made.

    :param results_dirs: a folder ``benchmarks.compare`` wrote, or several (:func:`read_folders`)
    :param dest: where to write (default: the one folder; several folders need it)
    :return: the destination, the results
    :raise ValueError: several folders without ``dest``, no valid result, or the same run twice
    """
    folders = [Path(results_dirs)] if isinstance(results_dirs, (str, Path)) else [Path(d) for d in results_dirs]
    if dest is None and len(folders) != 1:
        raise ValueError(f"{len(folders)} results folders need a destination (--dest)")
    dest = folders[0] if dest is None else Path(dest)
    results, problems = read_folders(folders)
    for problem in problems:
        print(f"left out: {problem}", file=sys.stderr)
    if not results:
        raise ValueError(f"no finished result file under {', '.join(map(str, folders))}")
    dest.mkdir(parents=True, exist_ok=True)
    return dest, results


def add_results_arguments(parser: argparse.ArgumentParser) -> None:
    """The arguments of a tool that reads results folders and writes beside them: ``RESULTS_DIR ...`` and ``--dest``."""
    parser.add_argument(
        "results_dirs",
        type=Path,
        nargs="+",
        metavar="RESULTS_DIR",
        help="a folder written by benchmarks.compare, or several read as one",
    )
    parser.add_argument("--dest", type=Path, help="where to write (default: RESULTS_DIR; several folders need it)")

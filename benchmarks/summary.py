"""
The summary table: one row per claim the project makes, computed from the committed result files.

Each claim (:data:`CLAIMS`) names an env, an integer algorithm, its baseline and the results folders under
``docs/benchmarks`` that hold their runs. Its row gives the budget, the seeds of each, the two final returns (the
last evaluation of each run, mean over seeds: the per-task tables' ``final return``), the ratio (where both
means are positive) or the difference of the two with the 95% percentile bootstrap interval of
``benchmarks.report`` (the same numbers as the tables), and a verdict: **ahead** or **behind** where the interval
excludes no difference (1 for a ratio, 0 for a difference), else **tied** (not separated at these seeds). A claim
whose runs are not all there yet has a row that says so. Where the folders hold ``random`` and ``oracle`` runs
(PowerGym's upper reference), the row also gives the normalized score (0 = uniform random, 1 = the oracle) of the
integer algorithm, its baseline and ``dss`` (OpenDSS's controllers), with their 95% bootstrap intervals.

The table goes to ``docs/benchmarks/README.md`` and, between the markers :data:`START` and :data:`END`, into the
project's ``README.md``; ``--check`` exits 1 when either differs from what the files give (the test suite runs it)::

    python -m benchmarks.summary            # rewrite both
    python -m benchmarks.summary --check    # are they what the result files give?
"""

import argparse
import posixpath
import sys
from dataclasses import dataclass
from pathlib import Path

from benchmarks import report
from benchmarks.runner import statistics, tables
from benchmarks.runner.results import write_text_atomic

ROOT = Path(__file__).resolve().parent.parent
RESULTS = Path("docs") / "benchmarks"  # the committed results folders, relative to the project's root
INDEX = RESULTS / "README.md"
START = "<!-- summary:start (python -m benchmarks.summary writes this table) -->"
END = "<!-- summary:end -->"


@dataclass(frozen=True)
class Claim:
    """
    One comparison the project reports.

    :param task: the task in words (``"Hopper (PyBullet), d17"``)
    :param env: the env id of the runs
    :param algo: the integer algorithm's folder name (``intsac-d17``)
    :param baseline: the baseline's folder name (``sac``, ``ppo``)
    :param folders: the results folders under ``docs/benchmarks`` that hold the two algorithms' runs
    :param page: the page (relative to ``docs/benchmarks``) where the campaign is described
    :param references: more folders to find the reference runs in (``random``, ``oracle``, ``dss`` on the same env
        and evaluation days), after ``folders``
    """

    task: str
    env: str
    algo: str
    baseline: str
    folders: tuple[str, ...]
    page: str
    references: tuple[str, ...] = ()


BULLET = ("bullet-1e5",)
CLAIMS = [
    *(
        Claim(f"{name} (PyBullet), {grid}", f"{name}BulletEnv-v0", f"intsac-{grid}", "sac", BULLET, "pybullet.md")
        for name in ("Reacher", "Hopper", "HalfCheetah", "Walker2D")
        for grid in ("d17", "d9")
    ),
    Claim(
        "PowerGym 13Bus, finite-horizon entries",
        "PowerGym-13Bus-v0",
        "intsac",
        "ppo",
        ("powergym-13bus-rescore/test-intsac-finite", "powergym-13bus-finite-1e5"),
        "powergym.md#13bus",
        ("powergym-tuned-1e5",),
    ),
    Claim(
        "PowerGym 34Bus, entries chosen at 1e5 steps",  # both learners' entries from the same procedure (issue 43)
        "PowerGym-34Bus-v0",
        "intsac",
        "ppo",
        ("powergym-34bus-fair",),
        "powergym.md#34bus-fair-the-plan-and-where-it-stands-issue-43",
    ),
    Claim(
        "PowerGym 123Bus, finite-horizon entries",
        "PowerGym-123Bus-v0",
        "intsac",
        "ppo",
        ("powergym-tuned-1e5",),
        "powergym.md#123bus",
    ),
    Claim(
        "PowerGym 8500Node, untuned entries",
        "PowerGym-8500Node-v0",
        "intsac",
        "ppo",
        ("powergym-8500-2e4",),
        "powergym.md#8500node-at-2e4-steps",
    ),
    Claim("Pendulum, d17", "Pendulum-v1", "intsac-d17", "sac", ("family",), "sac-family.md"),
    *(
        Claim(f"{env.split('-')[0]}, Discrete, categorical input", env, "intsac-cat", baseline, ("classic",), "classic.md")
        for env in ("CartPole-v1", "Acrobot-v1", "LunarLander-v3")
        for baseline in ("ppo", "dqn")  # SB3's two learners for Discrete actions, rl_zoo3's entries
    ),
]
COLUMNS = (
    "task",
    "budget",
    "seeds",
    "integer",
    "baseline",
    "integer's final return",
    "baseline's",
    "integer vs baseline [95% CI]",
    "verdict",
    "normalized: 0 random, 1 oracle [95% CI]",
)
REFERENCES = ("random", "oracle", "dss")


def _steps(group: list[dict]) -> str:
    steps = sorted({int(result["run"]["timesteps"]) for result in group})
    return " / ".join(f"{value:.0e}".replace("e+0", "e") for value in steps)


def claim_row(claim: Claim, root: Path = ROOT, base: str = "") -> dict[str, str]:
    """
    The summary's row of one claim, from its result files.

    :param claim: the claim
    :param root: the project's root (its ``docs/benchmarks`` holds the folders)
    :param base: where ``docs/benchmarks`` is from the page the table goes into (``""`` there,
        ``"docs/benchmarks/"`` from the project's README)
    :return: the row, one string per :data:`COLUMNS`
    """
    groups: dict[str, list[dict]] = {}  # each algorithm from the first of the folders that has it
    for name in (*claim.folders, *claim.references):
        folder = root / RESULTS / name
        wanted = (*REFERENCES, *((claim.algo, claim.baseline) if name in claim.folders else ()))
        found: dict[str, list[dict]] = {}
        for result in tables.read_folders([folder])[0] if folder.is_dir() else []:
            if result["run"]["env"] == claim.env and result["run"]["algo"] in wanted:
                found.setdefault(result["run"]["algo"], []).append(result)
        groups = {**found, **groups}
    page, _, anchor = claim.page.partition("#")
    task = f"[{claim.task}]({posixpath.normpath(base + page)}{'#' + anchor if anchor else ''})"
    mine, theirs = groups.get(claim.algo, []), groups.get(claim.baseline, [])
    if len(mine) < 2 or len(theirs) < 2:
        seeds = f"{len(mine)} / {len(theirs)}"
        return dict(
            zip(
                COLUMNS,
                (
                    task,
                    "",
                    seeds,
                    f"`{claim.algo}`",
                    f"`{claim.baseline}`",
                    "",
                    "",
                    "",
                    "not measured yet (fewer than 2 seeds)",
                    "",
                ),
            )
        )
    a, b = statistics.final_returns(mine), statistics.final_returns(theirs)
    statistic = statistics.ratio_or_difference(a, b)
    estimate, low, high = statistics.bootstrap_ci(a, b, statistic)
    neutral = 1.0 if statistic == "ratio" else 0.0
    verdict = "**ahead**" if low > neutral else "**behind**" if high < neutral else "tied"
    if statistic == "ratio":
        versus = f"ratio {estimate:.2f} [{low:.2f}, {high:.2f}]"
    else:
        versus = f"{estimate:+.3g} [{low:+.3g}, {high:+.3g}]"
    return dict(
        zip(
            COLUMNS,
            (
                task,
                _steps(mine),
                f"{len(mine)} / {len(theirs)}",
                f"`{claim.algo}`",
                f"`{claim.baseline}`",
                f"{a.mean():.4g} ± {statistics.seed_std(a):.3g}",
                f"{b.mean():.4g} ± {statistics.seed_std(b):.3g}",
                versus,
                verdict,
                normalized(groups, claim),
            ),
        )
    )


def normalized(groups: dict[str, list[dict]], claim: Claim) -> str:
    """The normalized scores of the integer algorithm, its baseline and ``dss`` (0 = uniform random, 1 = the oracle,
    :func:`benchmarks.statistics.normalized_ci`), or ``""`` without both references."""
    if not groups.get("random") or not groups.get("oracle"):
        return ""
    floor, ceiling = statistics.final_returns(groups["random"]), statistics.final_returns(groups["oracle"])
    cells = []
    for algo in (claim.algo, claim.baseline, "dss"):
        if groups.get(algo):
            estimate, low, high = statistics.normalized_ci(statistics.final_returns(groups[algo]), floor, ceiling)
            cells.append(f"{algo} {estimate:.2f} [{low:.2f}, {high:.2f}]")
    return "; ".join(cells)


def table(root: Path = ROOT, base: str = "") -> str:
    """The summary table in Markdown, with its one-line legend (``base``: see :func:`claim_row`)."""
    rows = [claim_row(claim, root, base) for claim in CLAIMS]
    legend = (
        "Final return: the last evaluation of each run, mean ± std (ddof 1) over seeds; seeds: integer / "
        "baseline; the interval: 95% percentile bootstrap over seeds (`benchmarks.report`'s). **ahead** / "
        "**behind**: the interval excludes no difference; tied: it does not (not separated at these seeds). "
        "Normalized (PowerGym): the final return on the scale 0 = uniform random actions, 1 = the oracle "
        "(a search of each hour's action with the simulator as its model, which sees the hour ahead). "
        "Generated by `python -m benchmarks.summary` from the committed result files."
    )
    return legend + "\n\n" + report.markdown_table(rows, COLUMNS)


def paste(text: str, block: str, where: str) -> str:
    """``text`` with what lies between :data:`START` and :data:`END` replaced by ``block``."""
    if START not in text or END not in text:
        raise ValueError(f"{where} has no summary markers ({START} ... {END})")
    head, rest = text.split(START, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{START}\n{block}\n{END}{tail}"


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.summary``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.summary", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--root", type=Path, default=ROOT, help="the project's root (default: this checkout)")
    parser.add_argument(
        "--check",
        action="store_true",
        help="exit 1 if README.md or docs/benchmarks/README.md differ from what the result files give",
    )
    args = parser.parse_args(argv)
    stale = []
    for name, base in (("README.md", f"{RESULTS.as_posix()}/"), (INDEX, "")):
        path = args.root / name
        old = path.read_text()
        block = table(args.root, base)
        new = paste(old, block, str(name))
        if new != old:
            stale.append(str(name))
            if not args.check:
                write_text_atomic(path, new)
    print(block)
    if args.check and stale:
        print(
            f"error: {', '.join(stale)}: the summary table is not what the result files give; run "
            "python -m benchmarks.summary",
            file=sys.stderr,
        )
        sys.exit(1)


if __name__ == "__main__":
    main()

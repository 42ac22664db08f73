"""
Copy the finished result files of a ``benchmarks.compare`` folder into another folder (the docs), as if the
sweep had written them there: the command's ``--out`` becomes the destination, and a checkpoint folder under
the user's home is written with ``~``, and a file named by its absolute path in the checkout the campaign ran from
(``--root``, default the current folder) is named relative to it, so that no file names the machine it ran on; a
command that names any other absolute path is refused, naming it.

    python -m benchmarks.publish ../campaign-results/tap2 docs/benchmarks/tap_rate/tap2 --root ../campaign

Campaigns run from a pinned checkout into a folder outside the repository (so that edits never change code under
a running job); this brings their results back. Invalid (unfinished, corrupt) files are left out and named; a
finished file already at the destination is replaced. Writes atomically; then run ``benchmarks.report`` or
``benchmarks.variants`` on the destination.
"""

import argparse
import sys
from pathlib import Path
from typing import Any

from benchmarks.runner.results import read_results, result_path, write_atomic


def published(result: dict[str, Any], dest: Path, home: Path, root: Path) -> dict[str, Any]:
    """
    ``result`` as the sweep would have written it into ``dest``.

    :param result: a result file's contents
    :param dest: the destination folder, as the command line names it (relative to the repository)
    :param home: the user's home folder, written ``~`` in a checkpoint folder or a command argument under it
    :param root: the checkout the sweep ran from (absolute): an argument under it (``--entry /.../x.yml``) is
        written relative to it, as if the command had been typed there
    :return: a copy, with ``--out`` in ``command`` set to ``dest`` and ``run.checkpoint.run_dir`` under ``~``;
        a ``--checkpoint-dir`` outside the home folder (a campaign's own, on that machine) is left out of
        ``command`` (the runner's default stands in for it) and written ``<checkpoint-dir>`` in ``run_dir``
    :raise ValueError: when another argument of ``command`` is an absolute path outside ``root`` and ``home``
    """
    result = {**result, "run": dict(result["run"])}
    command = list(result.get("command", []))
    if "--out" in command[:-1]:
        command[command.index("--out") + 1] = dest.as_posix()
    elsewhere = None
    if "--checkpoint-dir" in command[:-1]:
        at = command.index("--checkpoint-dir")
        folder = Path(command[at + 1]).expanduser()
        if not folder.is_relative_to(home):
            elsewhere = folder
            del command[at : at + 2]
    for at, argument in enumerate(command):
        if at > 0 and command[at - 1] == "--out" or not Path(argument).is_absolute():
            continue
        if Path(argument).is_relative_to(root):
            command[at] = Path(argument).relative_to(root).as_posix()
        elif Path(argument).is_relative_to(home):
            command[at] = (Path("~") / Path(argument).relative_to(home)).as_posix()
        else:
            raise ValueError(
                f"its command names {argument}, a path of the machine it ran on (outside the checkout "
                f"{root} and the home folder): pass --root the checkout it ran from"
            )
    result["command"] = command
    checkpoint = result["run"].get("checkpoint")
    if checkpoint and checkpoint.get("run_dir"):
        run_dir = Path(checkpoint["run_dir"])
        if run_dir.is_relative_to(home):
            run_dir = Path("~") / run_dir.relative_to(home)
        elif elsewhere is not None and run_dir.is_relative_to(elsewhere):
            run_dir = Path("<checkpoint-dir>") / run_dir.relative_to(elsewhere)
        result["run"]["checkpoint"] = {**checkpoint, "run_dir": run_dir.as_posix()}
    return result


def publish(source: Path, dest: Path, home: Path | None = None, root: Path | None = None) -> list[Path]:
    """
    Copy every finished result of ``source`` into ``dest`` (see :func:`published`).

    :param root: the checkout the sweep ran from (default: the current folder)
    :return: the files written
    :raise ValueError: when ``source`` holds no finished result, or a result whose command names a path of the
        machine (see :func:`published`); then nothing is written
    """
    home = Path.home() if home is None else home
    root = (Path.cwd() if root is None else root).resolve()
    results, problems = read_results(source)
    for problem in problems:
        print(f"left out: {problem}", file=sys.stderr)
    if not results:
        raise ValueError(f"no finished result file under {source}")
    copies = {}
    for result in results:
        run = result["run"]
        path = result_path(dest, run["env"], run["algo"], run["seed"])
        try:
            copies[path] = published(result, dest, home, root)
        except ValueError as error:
            raise ValueError(f"{result_path(source, run['env'], run['algo'], run['seed'])}: {error}") from error
    for path, copy in copies.items():
        write_atomic(path, copy)
    return list(copies)


def main(argv: list[str] | None = None) -> None:
    """Entry point of ``python -m benchmarks.publish``."""
    parser = argparse.ArgumentParser(
        prog="python -m benchmarks.publish", description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("source", type=Path, help="a folder written by benchmarks.compare")
    parser.add_argument("dest", type=Path, help="where the result files go (e.g. docs/benchmarks/NAME)")
    parser.add_argument("--root", type=Path, help="the checkout the sweep ran from, if not the current folder")
    args = parser.parse_args(argv)
    try:
        written = publish(args.source, args.dest, root=args.root)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        sys.exit(2)
    print(f"{len(written)} result files -> {args.dest}")


if __name__ == "__main__":
    main()

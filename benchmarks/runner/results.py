"""
Result files of ``benchmarks.compare``: one JSON file per run, written atomically, checked when read.

A run's file is ``<results>/<env id>/<algorithm>/seed_<k>.json``. It holds ``"format"`` (:data:`FORMAT`),
``"status": "done"``, the run's specification (``"run"``), the hyperparameters rl_zoo3 used, the learning curve
(``"curve"``: one entry per evaluation with ``timesteps``, ``mean``, ``std``, ``wall``, the episode
``returns`` and, in files written since the runner recorded them, ``terms``: per numeric entry of the env's step
``info``, its sum over an episode averaged over the evaluation's episodes), the wall-clock and CPU time, the
versions, the machine and the command; in files written since the runner recorded it, ``extension``: None, or
for a run extended to a larger ``--timesteps`` its ``budgets`` (of each leg), the entry's ``schedules`` and a
``note`` that says what it is (with schedules, not one run of the last budget: they ran over each budget in turn).
A file that cannot be parsed, lacks a key or is not finished is *invalid*: the runner redoes that run, the report
leaves it out.
"""

import contextlib
import errno
import json
import math
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

FORMAT = "sb3-intsac-benchmark/1"
CURVE_KEYS = ("timesteps", "mean", "std", "wall")
RUN_KEYS = ("env", "algo", "seed", "timesteps", "eval_freq", "eval_episodes")


class InvalidResult(ValueError):
    """A result file that is corrupt, half-written or not of this format."""


def result_path(results_dir: Path, env_id: str, algo: str, seed: int) -> Path:
    """
    Where the result of one run lives.

    :param results_dir: the sweep's folder
    :param env_id: gymnasium id (a ``/`` in a namespaced id becomes ``__``)
    :param algo: the benchmark's algorithm name, e.g. ``intsac-d9``
    :param seed: the run's seed
    :return: ``results_dir / env_id / algo / f"seed_{seed}.json"``
    :raise ValueError: an env id or algorithm that is no single folder name (``..``, a ``\\``, empty), or a seed that
        is no whole number: the path would leave ``results_dir``
    """
    for what, name in (("env id", env_id.replace("/", "__")), ("algorithm", algo)):
        if name in ("", ".", "..") or "/" in name or "\\" in name or "\0" in name:
            raise ValueError(f"{what} {name!r} is not a folder name: its result would not stay under {results_dir}")
    if isinstance(seed, bool) or not isinstance(seed, int):
        raise ValueError(f"seed {seed!r} is not a whole number")
    return Path(results_dir) / env_id.replace("/", "__") / algo / f"seed_{seed}.json"


def size_on_disk(path: Path) -> int:
    """Bytes in a file, or in all the files of a folder; 0 for a path that is not there."""
    if path.is_file():
        return path.stat().st_size
    return sum(item.stat().st_size for item in path.rglob("*") if item.is_file()) if path.is_dir() else 0


def disk_full(error: OSError, path: Path, needed: int, kept: str) -> OSError:
    """
    The error to raise when writing ``path`` ran out of space (``errno.ENOSPC``): it names the file, the space it
    needs and the space left, which the system's ``[Errno 28] No space left on device`` does not.

    :param error: the error the write raised
    :param path: what was being written
    :param needed: bytes it needs, at least (the previous version's size, or what was written before the error)
    :param kept: what is left as it was, in words ("the previous checkpoint ... is kept")
    :return: an ``OSError`` with ``errno.ENOSPC`` to raise ``from error``
    """
    folder = next((parent for parent in Path(path).parents if parent.exists()), Path("."))
    free = shutil.disk_usage(folder).free
    return OSError(
        errno.ENOSPC,
        f"no space left on the device to write {path}: it needs about "
        f"{needed / 2**20:.1f} MiB, {free / 2**20:.1f} MiB are free on {folder}'s file "
        f"system; {kept}",
    )


def _umask() -> int:
    """The process's umask (read by setting it, then setting it back)."""
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


@contextlib.contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """
    A temporary path beside ``path`` to write to; when the block ends without an error, it is flushed to disk and
    renamed over ``path``, so that a reader sees either the old file or the whole new one (on an error it is
    removed). The one atomic writer of the benchmarks: results, reports, figures, tables.

    :param path: the destination (its folder is created)
    """
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=f".tmp{path.suffix}")
    os.close(fd)
    try:
        yield Path(tmp)
        with open(tmp, "rb") as file:
            os.fsync(file.fileno())
        os.chmod(tmp, 0o666 & ~_umask())  # as open() would have made it (mkstemp's is 0600): readable by others
        os.replace(tmp, path)
    except OSError as error:
        needed = max(size_on_disk(Path(tmp)), size_on_disk(path))
        Path(tmp).unlink(missing_ok=True)
        if error.errno == errno.ENOSPC:
            kept = f"{path} is kept as it was" if path.exists() else f"{path} is not written"
            raise disk_full(error, path, needed, kept) from error
        raise
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_atomic(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` through :func:`atomic_path`."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)


def write_atomic(path: Path, data: dict[str, Any]) -> None:
    """
    Write ``data`` as JSON to ``path`` atomically (:func:`atomic_path`).

    :param path: the destination
    :param data: a JSON-serializable dict (other objects are written as their ``str()``)
    """
    write_text_atomic(path, json.dumps(data, indent=1, default=str, allow_nan=True) + "\n")


def read_result(path: Path) -> dict[str, Any]:
    """
    Read and check one result file.

    :param path: the file
    :return: its contents
    :raise InvalidResult: naming what is wrong (not JSON, another format, unfinished, a missing key, an empty
        or malformed curve)
    """
    try:
        data = json.loads(Path(path).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InvalidResult(f"{path}: not a readable JSON file ({error})") from error
    if not isinstance(data, dict) or data.get("format") != FORMAT:
        raise InvalidResult(f"{path}: not a result file of format {FORMAT}")
    if data.get("status") != "done":
        raise InvalidResult(f"{path}: run not finished (status {data.get('status')!r})")
    run = data.get("run")
    if not isinstance(run, dict) or any(key not in run for key in RUN_KEYS):
        raise InvalidResult(f"{path}: 'run' must hold {', '.join(RUN_KEYS)}")
    try:
        result_path(Path("."), run["env"], run["algo"], run["seed"])
    except (TypeError, ValueError) as error:  # a run that names a path outside any results folder
        raise InvalidResult(f"{path}: {error}") from error
    curve = data.get("curve")
    if not isinstance(curve, list) or not curve:
        raise InvalidResult(f"{path}: empty or missing learning curve")
    for point in curve:
        if not isinstance(point, dict) or any(not _is_number(point.get(key)) for key in CURVE_KEYS):
            raise InvalidResult(f"{path}: curve entry {point!r} lacks one of {', '.join(CURVE_KEYS)}")
    if not _is_number(data.get("wall_time")):
        raise InvalidResult(f"{path}: missing wall_time")
    return data


def read_results(results_dir: Path) -> tuple[list[dict[str, Any]], list[str]]:
    """
    Every valid result file under ``results_dir``.

    :param results_dir: the sweep's folder (searched recursively for ``seed_*.json``)
    :return: the results (sorted by path) and one message per invalid file
    """
    results, problems = [], []
    for path in sorted(Path(results_dir).rglob("seed_*.json")):
        try:
            results.append(read_result(path))
        except InvalidResult as error:
            problems.append(str(error))
    return results, problems


def _is_number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and not math.isnan(value)

"""Daily load profiles, built in memory the way PowerGym's ``loadprofile.py`` builds them
(docs/powergym.md, Episodes, load profiles, split).

PowerGym concatenates the system's loadshape CSVs into one hourly series and cuts it into blocks:
load ``j`` owns rows ``[j*24*E, (j+1)*24*E)`` and its profile ``e`` is the 24 rows starting at
``j*24*E + e*24``, where ``E = rows // (24 * n_loads)`` is the number of profiles. PowerGym writes
each profile as one CSV per load into the data folder; here the whole table is one array
``(E, n_loads, 24)`` kept in memory.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Sequence
from pathlib import Path

import numpy as np

HOURS = 24

_NEW_LOAD = re.compile(r"^\s*new\s+load\.(\S+)", re.IGNORECASE)
_REDIRECT = re.compile(r"^\s*redirect\s+(\S+)", re.IGNORECASE)
_LOAD_FILE_SUFFIXES = ("loads", "load", "loads_daily", "load_daily")


def _load_names_in(path: Path) -> list[str]:
    names = []
    for line in path.read_text(encoding="latin-1").splitlines():
        m = _NEW_LOAD.match(line)
        if m:
            if "daily" not in line.lower():
                raise ValueError(f"{path}: load {m.group(1)} has no daily loadshape; not a PowerGym *_daily file")
            names.append(m.group(1))
    return names


def find_load_names(master_path: Path) -> list[str]:
    """The daily loads of a PowerGym master, in file order, with their case as written
    (docs/powergym.md, Episodes, load profiles, split).
    """
    master_path = Path(master_path)
    names = _load_names_in(master_path)
    if names:
        return names
    for line in master_path.read_text(encoding="latin-1").splitlines():
        m = _REDIRECT.match(line)
        if m and Path(m.group(1)).stem.lower().endswith(_LOAD_FILE_SUFFIXES):
            names = _load_names_in(master_path.parent / m.group(1))
            if names:
                return names
            break
    raise ValueError(f"{master_path}: found no daily loads")


def is_loadshape_csv(name: str) -> bool:
    """Whether PowerGym reads a file of this name as a load shape: ``loadshape`` in it and ``.csv``, in any case
    (docs/powergym.md, Faithfulness, B8).
    """
    return "loadshape" in name.lower() and name.lower().endswith(".csv")


def loadshape_files(folder: Path, names: list[str]) -> list[Path]:
    """
    The load-shape CSVs of a ``loadshape/`` folder that PowerGym reads, in sorted order: the ``names`` (the
    manifest's files of that folder) that are load shapes and exist. Any other file in the folder (a stray copy
    such as ``LoadShape1 - Copy.csv``) is not read: it would change the profiles and so the train/test days.
    """
    return sorted(
        (folder / name for name in names if is_loadshape_csv(name) and (folder / name).is_file()), key=lambda p: p.name
    )


@functools.lru_cache(maxsize=16)
def _read_series(path: str, size: int, mtime_ns: int) -> np.ndarray:
    text = Path(path).read_text(encoding="latin-1")
    try:
        values = np.array(text.replace(",", " ").split(), dtype=np.float64)
    except ValueError as exc:
        raise ValueError(f"{path}: not a one-column CSV of numbers ({exc})") from None
    values.setflags(write=False)
    return values


def read_series(path: Path) -> np.ndarray:
    """One headerless, one-column loadshape CSV as a float64 vector (cached per process)."""
    st = Path(path).stat()
    return _read_series(str(path), st.st_size, st.st_mtime_ns)


def build_profiles(files: Sequence[Path], n_loads: int, scale: float = 1.0) -> np.ndarray:
    """All daily profiles, shape ``(E, n_loads, 24)``: ``[e, j, h]`` is load j's multiplier at row h of day e."""
    if not files:
        raise ValueError("no loadshape files")
    series = np.concatenate([read_series(p) for p in files])
    if scale != 1:
        series = series * scale
    n_profiles = len(series) // (HOURS * n_loads)
    if n_profiles == 0:
        raise ValueError(
            f"the loadshape series ({len(series)} rows from {[p.name for p in files]}) is shorter than one "
            f"day for each of the {n_loads} loads ({HOURS * n_loads} rows)"
        )
    used = series[: n_profiles * HOURS * n_loads]
    # row index j*24*E + e*24 + h  ->  [j, e, h]  ->  [e, j, h]
    profiles = used.reshape(n_loads, n_profiles, HOURS).transpose(1, 0, 2)
    return np.ascontiguousarray(profiles)

"""Where PowerGym's circuit data lives: find it, download it, verify it.

The project never ships upstream's data files. They are looked up in this order:

1. an explicit ``data_dir=`` argument;
2. the environment variable ``SB3_INTSAC_POWERGYM_DATA``;
3. a per-user cache directory (``$XDG_CACHE_HOME/sb3_intsac/powergym/<commit>``, on Windows
   ``%LOCALAPPDATA%``), filled on first use by downloading from the pinned upstream commit.

A data folder is laid out like upstream's repository: it holds ``systems/<system>/...``. Every file
is checked against ``manifest.tsv`` (git blob SHA-1s of upstream commit ``c9fc6d8``), shipped
with this package. Downloads are atomic (temporary file in the target folder, verify, rename),
time out, and an unreachable server gives one error that says what to set instead.
"""

from __future__ import annotations

import contextlib
import hashlib
import http.client
import os
import signal
import tempfile
import threading
import time
import urllib.error
import urllib.parse
import urllib.request
import warnings
from collections.abc import Iterable, Iterator
from dataclasses import dataclass
from importlib import resources
from pathlib import Path
from typing import Any

from sb3_intsac.cache import user_cache_dir

UPSTREAM_REPO = "siemens/powergym"
UPSTREAM_COMMIT = "c9fc6d8357308a1f2bd2389474b56089c2a6bd78"
DEFAULT_BASE_URL = f"https://raw.githubusercontent.com/{UPSTREAM_REPO}/{UPSTREAM_COMMIT}/"

#: Environment variable naming a data folder (one that holds ``systems/``).
DATA_ENV_VAR = "SB3_INTSAC_POWERGYM_DATA"
#: Environment variable overriding the download base URL (a mirror, or a local server in tests).
URL_ENV_VAR = "SB3_INTSAC_POWERGYM_URL"

#: Files that may be missing without the data being broken (docs/powergym.md, 8500Node): 8500-Node's load shape
#: is not in every copy of upstream's data; the 8500Node env then needs ``substitute_load_shape=True``.
OPTIONAL_FILES = frozenset({"systems/8500-Node/loadshape/bic_loadshape.csv"})

HOW_TO_GET = (
    f"Run `python -m sb3_intsac.envs.powergym download` (downloads {UPSTREAM_REPO}@{UPSTREAM_COMMIT[:7]} "
    f"into the user cache), or set {DATA_ENV_VAR} to a folder holding upstream's systems/ "
    "(a checkout of that commit), or pass data_dir=."
)


class PowerGymDataError(FileNotFoundError):
    """A data file is missing or does not match the manifest."""


class PowerGymDownloadError(OSError):
    """The data could not be downloaded."""


@dataclass(frozen=True)
class ManifestEntry:
    path: str  # relative to the data folder, with forward slashes
    sha1: str  # git blob SHA-1
    size: int | None  # bytes; None where upstream's manifest does not know it


def load_manifest() -> dict[str, ManifestEntry]:
    """The manifest shipped in the package, by relative path."""
    text = resources.files(__package__).joinpath("manifest.tsv").read_text(encoding="utf-8")
    entries = {}
    for line in text.splitlines()[1:]:
        if not line.strip():
            continue
        path, sha1, size = line.split("\t")
        entries[path] = ManifestEntry(path, sha1, int(size) if size.isdigit() else None)
    return entries


def git_blob_sha1(data: bytes) -> str:
    """The SHA-1 git gives a file's content (``git hash-object``)."""
    h = hashlib.sha1()
    h.update(b"blob %d\0" % len(data))
    h.update(data)
    return h.hexdigest()


def system_files(system_folder: str, manifest: dict | None = None) -> list[ManifestEntry]:
    manifest = manifest or load_manifest()
    prefix = f"systems/{system_folder}/"
    return [e for p, e in manifest.items() if p.startswith(prefix)]


_verified: dict[tuple, bool] = {}


def verify_file(root: Path, entry: ManifestEntry) -> None:
    """Raise :class:`PowerGymDataError` unless ``root/entry.path`` exists and matches the manifest."""
    path = root / entry.path
    try:
        st = path.stat()
    except (FileNotFoundError, NotADirectoryError):
        raise PowerGymDataError(f"PowerGym data file missing: {path}. {HOW_TO_GET}") from None
    key = (str(path), st.st_size, st.st_mtime_ns, entry.sha1)
    if key in _verified:
        return
    if entry.size is not None and st.st_size != entry.size:
        raise PowerGymDataError(
            f"PowerGym data file corrupt: {path} has {st.st_size} bytes, the manifest says {entry.size}. {HOW_TO_GET}"
        )
    digest = git_blob_sha1(path.read_bytes())
    if digest != entry.sha1:
        raise PowerGymDataError(
            f"PowerGym data file corrupt: {path} has git blob SHA-1 {digest}, the manifest says {entry.sha1}. {HOW_TO_GET}"
        )
    _verified[key] = True


def verify(root: str | Path, paths: Iterable[str]) -> None:
    """Verify the named manifest paths under ``root`` (each must exist and match)."""
    manifest = load_manifest()
    root = Path(root)
    for p in paths:
        verify_file(root, manifest[p])


def verify_system(root: str | Path, system_folder: str) -> list[str]:
    """Verify all of a system's files; return the optional files that are absent."""
    root = Path(root)
    absent = []
    for entry in system_files(system_folder):
        if entry.path in OPTIONAL_FILES and not (root / entry.path).exists():
            absent.append(entry.path)
            continue
        verify_file(root, entry)
    return absent


def folder_files(folder: str) -> list[str]:
    """The names of the manifest's files directly in ``folder`` (a path relative to the data folder)."""
    prefix = folder.rstrip("/") + "/"
    return sorted(p[len(prefix) :] for p in load_manifest() if p.startswith(prefix) and "/" not in p[len(prefix) :])


def unlisted_files(root: str | Path) -> list[str]:
    """Files under ``root/systems`` that the manifest does not list (the envs never read them), relative paths."""
    root = Path(root)
    manifest = load_manifest()
    found = (p.relative_to(root).as_posix() for p in (root / "systems").rglob("*") if p.is_file())
    return sorted(p for p in found if p not in manifest)


def verify_all(root: str | Path) -> list[str]:
    """Verify every manifest file under ``root``; return the optional files that are absent."""
    root = Path(root)
    absent = []
    for entry in load_manifest().values():
        if entry.path in OPTIONAL_FILES and not (root / entry.path).exists():
            absent.append(entry.path)
            continue
        verify_file(root, entry)
    return absent


def default_cache_dir() -> Path:
    """The per-user cache folder for this commit's data."""
    return user_cache_dir("powergym", UPSTREAM_COMMIT[:12])


def _as_data_root(folder: Path) -> Path:
    """Accept a folder holding ``systems/`` or the ``systems/`` folder itself."""
    if (folder / "systems").is_dir():
        return folder
    if folder.name == "systems" and folder.is_dir():
        return folder.parent
    return folder


def find_data_dir(
    data_dir: None | str | Path = None,
    system_folder: str | None = None,
    download: bool = True,
) -> Path:
    """The data folder to use (holding ``systems/``), verified for ``system_folder`` if given.

    Only the per-user cache is ever written to (downloaded into on first use when ``download``);
    an explicit ``data_dir`` or ``$SB3_INTSAC_POWERGYM_DATA`` is used read-only.
    """
    if data_dir is None and os.environ.get(DATA_ENV_VAR):
        data_dir = os.environ[DATA_ENV_VAR]
    if data_dir is not None:
        root = _as_data_root(Path(data_dir).expanduser())
        if not root.is_dir():
            raise PowerGymDataError(f"PowerGym data folder {root} does not exist. {HOW_TO_GET}")
        if system_folder is not None:
            verify_system(root, system_folder)
        return root
    root = default_cache_dir()
    if system_folder is not None:
        try:
            verify_system(root, system_folder)
        except PowerGymDataError:
            if not download:
                raise
            fetch(root, [e.path for e in system_files(system_folder)])
            verify_system(root, system_folder)
    return root


def _download_one(url: str, dest: Path, entry: ManifestEntry, timeout: float, deadline: float) -> None:
    try:
        dest.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(dir=dest.parent, prefix=f".{dest.name}.", suffix=".part")
    except OSError as exc:  # the machine may well be online: it is the folder
        raise PowerGymDataError(
            f"cannot write the PowerGym data into {dest.parent} ({exc.strerror or exc}). Make it writable, or set "
            f"{DATA_ENV_VAR} to a folder holding upstream's systems/ (or pass data_dir=)."
        ) from None
    tmp = Path(tmp_name)
    try:
        with os.fdopen(fd, "wb") as out, urllib.request.urlopen(url, timeout=timeout) as response:
            expected = response.headers.get("Content-Length")
            received = 0
            while True:
                if time.monotonic() > deadline:  # a server that trickles bytes never trips the per-read timeout
                    raise PowerGymDownloadError(
                        f"download of {url} is too slow: not done within the deadline ({received} bytes so far); "
                        "nothing was written. Try again later, give a longer --deadline, or use a mirror "
                        f"({URL_ENV_VAR})."
                    )
                chunk = response.read1(1 << 16)  # what has arrived: the deadline is checked as bytes come
                if not chunk:
                    break
                out.write(chunk)
                received += len(chunk)
            if expected is not None and received != int(expected):
                raise PowerGymDownloadError(
                    f"download of {url} was cut short ({received} of {expected} bytes); nothing was written. "
                    "Run the download again."
                )
        data = tmp.read_bytes()
        digest = git_blob_sha1(data)
        if digest != entry.sha1:
            raise PowerGymDataError(
                f"downloaded {url} does not match the manifest (git blob SHA-1 {digest}, expected {entry.sha1}); "
                "nothing was written"
            )
        os.replace(tmp, dest)
    finally:
        if tmp.exists():
            tmp.unlink()


def check_base_url(base_url: str) -> str:
    """
    :return: ``base_url`` ending in ``/``
    :raise ValueError: it is not an ``http://``, ``https://`` or ``file://`` URL
    """
    parsed = urllib.parse.urlparse(base_url)
    if parsed.scheme not in ("http", "https", "file") or (parsed.scheme != "file" and not parsed.netloc):
        raise ValueError(f"{base_url!r} is not a URL: expected http://HOST/..., https://HOST/... or file:///...")
    return base_url if base_url.endswith("/") else base_url + "/"


@contextlib.contextmanager
def _cleanup_on_sigterm() -> Iterator[None]:
    """Turn SIGTERM into an exception while downloading, so that the ``.part`` file in flight is removed."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def terminate(signum: int, frame: Any) -> None:
        raise SystemExit(128 + signum)

    previous = signal.signal(signal.SIGTERM, terminate)
    try:
        yield
    finally:
        signal.signal(signal.SIGTERM, previous)


def _remove_empty_folders(root: Path, keep_root: bool) -> None:
    """Remove the empty folders a failed download left under ``root`` (and ``root`` unless ``keep_root``)."""
    if not root.is_dir():
        return
    for folder in sorted((p for p in root.rglob("*") if p.is_dir()), key=lambda p: len(p.parts), reverse=True):
        with contextlib.suppress(OSError):
            folder.rmdir()  # only succeeds when empty
    if not keep_root:
        with contextlib.suppress(OSError):
            root.rmdir()


def fetch(
    dest: str | Path | None = None,
    paths: Iterable[str] | None = None,
    base_url: str | None = None,
    timeout: float = 30.0,
    deadline: float = 600.0,
) -> Path:
    """Download (the named, else all) manifest files into ``dest`` that are not already there and valid.

    A file is written only once complete and verified (a temporary ``.part`` file is renamed); a failed or
    interrupted download (an exception, Ctrl-C, SIGTERM) leaves neither ``.part`` files nor empty folders.

    :param dest: target data folder (default: the per-user cache)
    :param paths: manifest paths (default: every file of the manifest)
    :param base_url: where ``<base_url><path>`` is served (default: ``$SB3_INTSAC_POWERGYM_URL``, else
        upstream's pinned commit on GitHub)
    :param timeout: seconds before a stalled connection (no byte at all) is given up
    :param deadline: seconds for the whole download, however the server trickles its bytes
    :return: the data folder
    :raise ValueError: ``base_url`` is not a URL, or a path is not in the manifest
    """
    manifest = load_manifest()
    root = Path(dest).expanduser() if dest is not None else default_cache_dir()
    base_url = check_base_url(base_url or os.environ.get(URL_ENV_VAR) or DEFAULT_BASE_URL)
    wanted = list(paths) if paths is not None else list(manifest)
    unknown = [p for p in wanted if p not in manifest]
    if unknown:
        raise ValueError(f"not in the PowerGym manifest: {unknown}")
    root_existed = root.is_dir()
    try:
        with _cleanup_on_sigterm():
            _fetch_files(root, manifest, wanted, base_url, timeout, time.monotonic() + deadline)
    except BaseException:
        _remove_empty_folders(root, keep_root=root_existed)
        raise
    return root


def _fetch_files(
    root: Path, manifest: dict[str, ManifestEntry], wanted: list[str], base_url: str, timeout: float, deadline: float
) -> None:
    for p in wanted:
        entry = manifest[p]
        try:
            verify_file(root, entry)
            continue
        except PowerGymDataError:
            pass
        url = base_url + p
        try:
            _download_one(url, root / p, entry, timeout, deadline)
        except urllib.error.HTTPError as exc:
            if p in OPTIONAL_FILES:
                warnings.warn(f"optional PowerGym file {p} is not available ({url}: HTTP {exc.code}); skipped", stacklevel=3)
                continue
            raise PowerGymDownloadError(f"could not download {url}: HTTP {exc.code} {exc.reason}. {HOW_TO_GET}") from None
        except PowerGymDownloadError:
            raise
        except PowerGymDataError as exc:
            if p in OPTIONAL_FILES:
                warnings.warn(f"optional PowerGym file {p} skipped: {exc}", stacklevel=3)
                continue
            raise
        except (urllib.error.URLError, OSError, http.client.HTTPException) as exc:
            reason = getattr(exc, "reason", exc)
            raise PowerGymDownloadError(
                f"could not download PowerGym data from {url} ({reason}); is this machine offline? "
                f"Set {DATA_ENV_VAR} to a folder holding upstream's systems/ (a checkout of "
                f"{UPSTREAM_REPO}@{UPSTREAM_COMMIT[:7]}), pass data_dir=, or set {URL_ENV_VAR} to a mirror."
            ) from None

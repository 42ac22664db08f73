"""
Checkpoints of one ``benchmarks.compare`` run, so that a killed run continues where it was.

A run's checkpoints live in ``<checkpoint dir>/<env id>/<algorithm>/seed_<k>-<hash>/step_<N>/``, where the
hash is that of the run's specification without its budget (:func:`run_checkpoint_dir`). One checkpoint is a
folder holding

* ``model.zip``: the model as SB3 saves it (parameters, optimizer states, ``num_timesteps``, the learning-rate
  schedule's progress, the entropy coefficient);
* ``replay_buffer.pkl``: the replay buffer of an off-policy algorithm;
* ``vecnormalize.pkl``: the ``VecNormalize`` statistics, where the entry normalizes;
* ``rng.pkl``: the random states of Python, NumPy, PyTorch and of the training and evaluation envs;
* ``state.json`` (written last): the run's specification, ``num_timesteps``, the evaluation curve so far, the
  steps at which the run was resumed before, the wall-clock seconds trained so far, the hyperparameters it trains
  with (its YAML entry, as its result file records them: ``benchmarks.compare`` refuses to resume it with another
  entry), and the SHA-256 of every other file.

A checkpoint is written into a temporary folder that is renamed into place once complete, so a kill leaves either
the whole checkpoint or none. While a process trains the run it holds the run's folder (:func:`claim`: an exclusive
lock on ``<run folder>/lock``), so two runners on the same checkpoint folder (two sweeps on one ``--out``, or on
two ``--out`` with one ``--checkpoint-dir``) never train the same run side by side, each writing its checkpoints
over the other's: the second one leaves the run to the first and says so. The two newest are kept: when the newest
cannot be read (a file missing, a hash that does not match, another run's), the run falls back to the one before,
and says so.

A checkpoint is code: its pickles run whatever they hold when they are read, and the SHA-256 in ``state.json``
only catches damage, not whoever can rewrite both. So the folders are created private (0700, files 0600), and on
POSIX a checkpoint is read only when its files and the folders of the run (``step_<N>``, ``seed_<k>-<hash>``, the
algorithm's and the env's) belong to this user and no one else can write them (:func:`check_private`); any other is
skipped, said so, like a corrupt one.
"""

import contextlib
import errno
import hashlib
import json
import os
import pickle
import random
import shutil
import tempfile
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path
from typing import Any

try:
    import fcntl
except ImportError:  # Windows: no advisory locks, so no claim (see :func:`claim`)
    fcntl = None  # type: ignore[assignment]

import numpy as np
import torch

from benchmarks.runner.results import disk_full, size_on_disk
from sb3_intsac.cache import user_cache_dir

STATE_FILE = "state.json"
LOCK_FILE = "lock"  # held by the process training the run; holds its pid
KEEP = 2  # checkpoints kept per run: the newest and the one before, to fall back to
DEFAULT_EVERY = 10_000


def default_checkpoint_dir() -> Path:
    """``<user cache>/sb3_intsac/benchmarks/checkpoints``."""
    return user_cache_dir("benchmarks", "checkpoints")


def run_checkpoint_dir(root: Path, spec: dict[str, Any]) -> Path:
    """
    The folder of one run's checkpoints: ``root / <env id> / <algorithm> / seed_<k>-<hash of the specification>``.

    It is found from the run's specification without its budget (``benchmarks.runner.spec.checkpoint_spec``), not
    from the results folder: the same run continues wherever its results go (another ``--out``), and a larger
    budget continues from the smaller one's end.

    :param root: the checkpoint folder (``--checkpoint-dir``)
    :param spec: the run's specification without its budget
    :return: the folder
    """
    digest = hashlib.sha256(json.dumps(spec, sort_keys=True, default=str).encode()).hexdigest()[:12]
    return Path(root) / str(spec["env"]).replace("/", "__") / str(spec["algo"]) / f"seed_{spec['seed']}-{digest}"


class InvalidCheckpoint(ValueError):
    """A checkpoint folder that is incomplete, corrupt, of another run, or one that others could have written."""


def private_folder(path: Path, levels: int) -> Path:
    """
    Create ``path`` and the ``levels - 1`` folders above it that are missing, each private to this user (0700).

    :param path: the folder
    :param levels: how many folders, from ``path`` upwards, are the checkpoints' own (made 0700 when created)
    :return: ``path``
    """
    chain = [path, *list(path.parents)[: levels - 1]]
    for folder in reversed(chain):
        if not folder.exists():
            folder.mkdir(mode=0o700, parents=True, exist_ok=True)
            os.chmod(folder, 0o700)
    return path


def check_private(folder: Path) -> None:
    """
    Refuse a checkpoint that someone other than this user could have written.

    A checkpoint's pickles run code when read, so on POSIX every file of ``folder`` and ``folder`` itself with the
    three folders above it (``seed_<k>-<hash>``, the algorithm's, the env's) must belong to this user and be
    writable by no one else. Where there are no user ids (Windows) nothing is checked.

    :param folder: a ``step_<N>`` folder
    :raise InvalidCheckpoint: naming the path, its owner and its mode
    """
    if not hasattr(os, "getuid"):
        return
    user = os.getuid()
    for path in [*sorted(folder.iterdir()), folder, *list(folder.parents)[:3]]:
        info = path.lstat()
        if info.st_uid != user or info.st_mode & 0o022 or path.is_symlink():
            raise InvalidCheckpoint(
                f"{path} belongs to user id {info.st_uid} with mode {oct(info.st_mode & 0o777)}: a checkpoint is "
                f"code (pickles), so it is read only when its files and folders are this user's (id {user}) and "
                "no one else can write them; it is not read"
            )


class RunInProgress(RuntimeError):
    """Another process holds the run's checkpoint folder: it is training the run now."""


@contextlib.contextmanager
def claim(run_dir: Path) -> Iterator[None]:
    """
    Hold a run's checkpoint folder for as long as the block runs.

    An exclusive, non-blocking ``flock`` on ``run_dir / LOCK_FILE``, which holds the holder's pid. The kernel
    releases it when the holder ends, however it ends (a SIGKILL, the end of a session), so a stale lock never
    keeps a run from being resumed. Where ``fcntl`` does not exist (Windows) nothing is held.

    :param run_dir: the run's checkpoint folder (:func:`run_checkpoint_dir`); created if missing
    :raise RunInProgress: another process holds it, naming that process's pid
    """
    if fcntl is None:
        yield
        return
    private_folder(run_dir, 3)
    with open(run_dir / LOCK_FILE, "a+") as handle:
        try:
            fcntl.flock(handle, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            handle.seek(0)
            holder = handle.read().strip() or "unknown"
            raise RunInProgress(
                f"another process (pid {holder}) is training this run, from {run_dir}; it is left to that process"
            ) from None
        handle.seek(0)
        handle.truncate()
        handle.write(f"{os.getpid()}\n")
        handle.flush()
        try:
            yield
        finally:
            fcntl.flock(handle, fcntl.LOCK_UN)


@dataclass
class Checkpoint:
    """A checkpoint that was read back and checked (its files exist and match their hashes)."""

    folder: Path
    num_timesteps: int
    curve: list[dict[str, Any]]
    resumed_from: list[int]
    run: dict[str, Any]
    elapsed: float  # wall-clock seconds the run had trained for when the checkpoint was written
    hyperparams: dict[str, Any] | None = None  # what it was trained with; None in a checkpoint of an older version
    budgets: list[int] | None = None  # the budget of each leg, more than one for an extended run

    @property
    def model(self) -> Path:
        return self.folder / "model.zip"

    @property
    def replay_buffer(self) -> Path | None:
        path = self.folder / "replay_buffer.pkl"
        return path if path.exists() else None

    @property
    def vecnormalize(self) -> Path | None:
        path = self.folder / "vecnormalize.pkl"
        return path if path.exists() else None

    def rng_states(self) -> dict[str, Any]:
        """The random states saved with the checkpoint (see :func:`rng_states`)."""
        with open(self.folder / "rng.pkl", "rb") as file:
            return pickle.load(file)


def _sha256(path: Path) -> str:
    digest = hashlib.sha256()
    with open(path, "rb") as file:
        for block in iter(lambda: file.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def _fsync_folder(folder: Path) -> None:
    for path in folder.iterdir():
        with open(path, "rb") as file:
            os.fsync(file.fileno())


def rng_states(env: Any, eval_env: Any) -> dict[str, Any]:
    """
    The random states a run depends on besides the model's: Python's, NumPy's and PyTorch's global generators,
    and the ``np_random`` generator of every env of the training and evaluation ``VecEnv``.
    """
    return dict(
        python=random.getstate(),
        numpy=np.random.get_state(),
        torch=torch.get_rng_state(),
        env=env.unwrapped.get_attr("np_random"),
        eval_env=eval_env.unwrapped.get_attr("np_random"),
    )


def restore_rng_states(states: dict[str, Any], env: Any, eval_env: Any) -> None:
    """
    Put back what :func:`rng_states` saved.

    The envs are reset first (the innermost ``VecEnv``, so that no ``VecNormalize`` statistics change): a
    ``VecEnv`` applies the seed it was given at its next reset, which would otherwise replay the run's first
    episodes instead of continuing its random stream.
    """
    random.setstate(states["python"])
    np.random.set_state(states["numpy"])
    torch.set_rng_state(states["torch"])
    for wrapped, generators in ((env, states["env"]), (eval_env, states["eval_env"])):
        vec_env = wrapped.unwrapped
        vec_env.reset()
        for index, generator in enumerate(generators):
            vec_env.set_attr("np_random", generator, indices=index)


def save(
    run_dir: Path,
    model: Any,
    eval_env: Any,
    run: dict[str, Any],
    curve: list[dict[str, Any]],
    resumed_from: list[int],
    elapsed: float,
    hyperparams: dict[str, Any],
    budgets: list[int],
) -> Path:
    """
    Write one checkpoint atomically and keep the :data:`KEEP` newest of those with at most its steps.

    Those with more steps (of the run extended to a larger budget, when this one trains to a smaller) are left
    alone: that run kept at most :data:`KEEP` of its own, and this one keeps its newest beside them.
    The temporary folders a killed writer left behind are removed first: only the process that holds the run's
    claim (:func:`claim`) writes into its folder.

    :param run_dir: the run's checkpoint folder (:func:`run_checkpoint_dir`)
    :param model: the SB3 model being trained
    :param eval_env: the evaluation ``VecEnv``
    :param run: the run's specification
    :param curve: the evaluations so far
    :param resumed_from: the steps at which the run was resumed earlier
    :param elapsed: wall-clock seconds the run has trained for, over all its legs
    :param hyperparams: the hyperparameters it trains with, as its result file records them
    :param budgets: the budgets it was trained to, in order (one; more for a run extended to a larger budget)
    :return: the checkpoint's folder
    """
    private_folder(run_dir, 3)
    for stale in run_dir.glob(".step_*"):  # a writer killed mid-write (its checkpoint never became step_<N>)
        if stale.is_dir():
            shutil.rmtree(stale, ignore_errors=True)
    steps = int(model.num_timesteps)
    temporary = Path(tempfile.mkdtemp(dir=run_dir, prefix=f".step_{steps}."))
    try:
        model.save(temporary / "model.zip")
        if hasattr(model, "replay_buffer") and model.replay_buffer is not None:
            model.save_replay_buffer(temporary / "replay_buffer.pkl")
        vec_normalize = model.get_vec_normalize_env()
        if vec_normalize is not None:
            vec_normalize.save(str(temporary / "vecnormalize.pkl"))
        with open(temporary / "rng.pkl", "wb") as file:
            pickle.dump(rng_states(model.get_env(), eval_env), file)
        for path in temporary.iterdir():
            os.chmod(path, 0o600)
        files = {path.name: _sha256(path) for path in sorted(temporary.iterdir())}
        state = dict(
            num_timesteps=steps,
            curve=curve,
            resumed_from=resumed_from,
            run=run,
            elapsed=elapsed,
            hyperparams=hyperparams,
            budgets=budgets,
            files=files,
        )
        (temporary / STATE_FILE).write_text(json.dumps(state, indent=1, default=str))
        os.chmod(temporary / STATE_FILE, 0o600)
        _fsync_folder(temporary)
        final = run_dir / f"step_{steps}"
        if final.exists():
            shutil.rmtree(final)
        os.replace(temporary, final)
    except OSError as error:
        written = size_on_disk(temporary)
        shutil.rmtree(temporary, ignore_errors=True)
        if error.errno != errno.ENOSPC:
            raise
        previous = checkpoints(run_dir)
        needed = max(written, size_on_disk(previous[0]) if previous else 0)
        kept = f"the previous checkpoint {previous[0]} is kept" if previous else "there is no earlier checkpoint"
        raise disk_full(error, run_dir / f"step_{steps}", needed, kept) from error
    except BaseException:
        shutil.rmtree(temporary, ignore_errors=True)
        raise
    for old in [path for path in checkpoints(run_dir) if int(path.name[5:]) <= steps][KEEP:]:
        shutil.rmtree(old, ignore_errors=True)
    return final


def checkpoints(run_dir: Path) -> list[Path]:
    """The run's checkpoint folders, newest (most steps) first; temporary folders are not listed."""
    if not run_dir.is_dir():
        return []
    found = [path for path in run_dir.iterdir() if path.is_dir() and path.name.startswith("step_") and path.name[5:].isdigit()]
    return sorted(found, key=lambda path: int(path.name[5:]), reverse=True)


def read(folder: Path, spec: dict[str, Any]) -> Checkpoint:
    """
    Read and check one checkpoint.

    :param folder: a ``step_<N>`` folder
    :param spec: the run's specification without its budget; the checkpoint's must match it
    :raise InvalidCheckpoint: naming what is wrong
    """
    check_private(folder)
    try:
        state = json.loads((folder / STATE_FILE).read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise InvalidCheckpoint(f"{folder}: no readable {STATE_FILE} ({error})") from error
    if not isinstance(state, dict) or not isinstance(state.get("files"), dict):
        raise InvalidCheckpoint(f"{folder}: {STATE_FILE} is not a checkpoint's")
    for name, digest in state["files"].items():
        path = folder / name
        if not path.is_file():
            raise InvalidCheckpoint(f"{folder}: {name} is missing")
        if _sha256(path) != digest:
            raise InvalidCheckpoint(f"{folder}: {name} is corrupt (its SHA-256 does not match)")
    if "model.zip" not in state["files"] or "rng.pkl" not in state["files"]:
        raise InvalidCheckpoint(f"{folder}: the model or the random states are missing")
    saved = {key: value for key, value in state.get("run", {}).items() if key in spec}
    if json.loads(json.dumps(saved, default=str)) != json.loads(json.dumps(spec, default=str)):
        raise InvalidCheckpoint(f"{folder}: made for another run ({saved} instead of {spec})")
    try:
        return Checkpoint(
            folder,
            int(state["num_timesteps"]),
            list(state["curve"]),
            list(state["resumed_from"]),
            state["run"],
            float(state["elapsed"]),
            state.get("hyperparams"),
            [int(budget) for budget in state.get("budgets", [state["run"]["timesteps"]])],
        )
    except (KeyError, TypeError, ValueError) as error:
        raise InvalidCheckpoint(f"{folder}: {STATE_FILE} lacks {error}") from error


def latest(run_dir: Path, spec: dict[str, Any], budget: int, log: Any = print) -> Checkpoint | None:
    """
    The newest usable checkpoint of a run; unusable ones are reported through ``log`` and skipped.

    :param run_dir: the run's checkpoint folder
    :param spec: the run's specification without its budget (see :func:`read`)
    :param budget: the run's env steps; a checkpoint past them is not used when it is a longer run's (one saved at
        the end of a run of ``budget`` steps is used: it passes the budget by the last rollout's extra steps when
        ``train_freq`` does not divide the budget)
    :param log: where the messages go
    :return: the checkpoint, or None when there is none usable
    """
    found = checkpoints(run_dir)
    for folder in found:
        try:
            checkpoint = read(folder, spec)
        except InvalidCheckpoint as error:
            log(f"checkpoint not usable, trying the one before: {error}")
            continue
        if checkpoint.num_timesteps <= budget or checkpoint.run.get("timesteps") == budget:
            return checkpoint
        log(f"checkpoint {folder} is past this run's budget of {budget} steps, trying the one before")
    if found:
        log(f"no usable checkpoint in {run_dir}: the run starts from step 0")
    return None

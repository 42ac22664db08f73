"""Shared fixtures and helpers: one torch thread, where the PowerGym feeder data is, a recording env."""

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

from benchmarks.runner.results import FORMAT, result_path, write_atomic
from sb3_intsac.envs.powergym.data import DATA_ENV_VAR

REPO_ROOT = Path(__file__).resolve().parents[1]


def powergym_data_dir() -> Path:
    """``$SB3_INTSAC_POWERGYM_DATA`` (relative to the repository root when relative), else ``../shared/powergym``."""
    if os.environ.get(DATA_ENV_VAR):
        path = Path(os.environ[DATA_ENV_VAR])
        if not path.is_absolute() and not path.exists():
            path = REPO_ROOT / path  # CI gives it relative to the repository root
        assert (path / "systems").is_dir(), f"{DATA_ENV_VAR}={path} holds no systems/ folder"
        return path.resolve()
    path = REPO_ROOT.parent / "shared" / "powergym"
    if not (path / "systems").is_dir():
        pytest.skip(f"no PowerGym data: set {DATA_ENV_VAR} to a folder holding upstream's systems/")
    return path


@pytest.fixture(scope="module")
def data_dir() -> Path:
    return powergym_data_dir()


@pytest.fixture
def powergym_data_env(data_dir: Path, monkeypatch: pytest.MonkeyPatch) -> Path:
    """
    The data folder, also as ``$SB3_INTSAC_POWERGYM_DATA`` for this test: for code under test that finds the
    data the way a user's code does (by the variable, else the user cache), in this process.
    """
    monkeypatch.setenv(DATA_ENV_VAR, str(data_dir))
    return data_dir


@pytest.fixture(autouse=True)
def one_thread():
    """Tiny networks on a shared machine: one torch thread is several times faster than two."""
    threads = th.get_num_threads()
    th.set_num_threads(1)
    yield
    th.set_num_threads(threads)


class RecordActionEnv(gym.Env):
    """A one-step env with any action space that records the action it receives."""

    observation_space = spaces.Box(-1, 1, (2,), np.float32)

    def __init__(self, action_space: spaces.Space):
        self.action_space = action_space
        self.received = []

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def step(self, action):
        assert self.action_space.contains(action), f"{action!r} not in {self.action_space}"
        self.received.append(action)
        return np.zeros(2, np.float32), 0.0, False, False, {}


def assert_only_the_box_range_warning(check) -> None:
    """Run ``check`` (SB3's ``check_env(env, warn=True)``) and assert that it warns of nothing but the Box's range:
    an integer box spans the integers ``0..n_k-1``, which the integer policies map onto [-1, 1] themselves."""
    import warnings

    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        check()
    others = [str(w.message) for w in caught if "symmetric and normalized Box action space" not in str(w.message)]
    assert others == [], others


def fake_result(out: Path, env: str, algo: str, seed: int, final: float, timesteps: int = 10) -> None:
    """A finished result file of ``benchmarks.compare`` with one evaluation, of return ``final``."""

    run = dict(env=env, algo=algo, seed=seed, timesteps=timesteps, eval_freq=timesteps, eval_episodes=1)
    write_atomic(
        result_path(out, env, algo, seed),
        dict(
            format=FORMAT,
            status="done",
            preset="gumbel-rao",
            run=run,
            hyperparams={},
            wall_time=1.0,
            curve=[dict(timesteps=timesteps, mean=final, std=0.0, wall=1.0, returns=[final])],
        ),
    )


# ---- the benchmark runner's command line, shared by its test files
REPO = REPO_ROOT
TINY = ["--timesteps", "200", "--eval-freq", "100", "--eval-episodes", "2"]
TIMEOUT = 300


def compare_command(out: Path, *args: str) -> list[str]:
    """The runner's command line; the checkpoints go beside ``out`` (never into the user's cache)."""
    checkpoints = out.parent / f"{out.name}-checkpoints"
    return [sys.executable, "-m", "benchmarks.compare", "--out", str(out), "--checkpoint-dir", str(checkpoints), *args]


def run_compare(out: Path, data_dir: Path, *args: str) -> subprocess.CompletedProcess:
    result = subprocess.run(
        compare_command(out, *args), cwd=REPO, env=environment(data_dir), capture_output=True, text=True, timeout=TIMEOUT
    )
    return result


def environment(data_dir: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONUNBUFFERED": "1", "SB3_INTSAC_POWERGYM_DATA": str(data_dir)}


def assert_ok(result: subprocess.CompletedProcess) -> None:
    assert result.returncode == 0, f"exit {result.returncode}\n{result.stdout[-4000:]}\n{result.stderr[-4000:]}"


def expected_files(out: Path, envs_algos: dict[str, list[str]], seeds: int) -> list[Path]:
    return [result_path(out, env, algo, seed) for env, algos in envs_algos.items() for algo in algos for seed in range(seeds)]


def curve_result(out: Path, env: str, algo: str, seed: int, means: list[float]) -> None:
    """A finished result file whose run evaluated ``means`` at steps 100, 200, ... (one minute apart)."""
    run = dict(env=env, algo=algo, seed=seed, timesteps=100 * len(means), eval_freq=100, eval_episodes=1)
    steps = [0] if algo in ("random", "dss", "oracle") else [100 * (k + 1) for k in range(len(means))]
    write_atomic(
        result_path(out, env, algo, seed),
        dict(
            format=FORMAT,
            status="done",
            preset="powergym",
            run=run,
            hyperparams={},
            wall_time=60.0 * len(means),
            curve=[
                dict(timesteps=t, mean=m, std=0.0, wall=60.0 * (k + 1), returns=[m])
                for k, (t, m) in enumerate(zip(steps, means))
            ],
        ),
    )

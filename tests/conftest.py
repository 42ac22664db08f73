"""Shared fixtures and helpers: one torch thread, where the PowerGym feeder data is, a recording env."""

import os
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces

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
    from benchmarks.runner.results import FORMAT, result_path, write_atomic

    run = dict(env=env, algo=algo, seed=seed, timesteps=timesteps, eval_freq=timesteps, eval_episodes=1)
    write_atomic(result_path(out, env, algo, seed), dict(
        format=FORMAT, status="done", preset="gumbel-rao", run=run, hyperparams={}, wall_time=1.0,
        curve=[dict(timesteps=timesteps, mean=final, std=0.0, wall=1.0, returns=[final])]))

"""Shared fixtures: where the PowerGym feeder data is."""

import os
from pathlib import Path

import pytest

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

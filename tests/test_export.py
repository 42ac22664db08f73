"""ONNX export: the graph gives the integers of the PyTorch policy, VecNormalize included; the docs example runs."""

import os
import re
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.envs import SimpleMultiObsEnv
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

pytest.importorskip("onnxruntime", reason="the export extra (onnx, onnxruntime) is not installed")

from sb3_intsac import Discretize, IntegerCrossQ, IntegerSAC, IntegerSACPolicy, IntegerTQC, MultiDiscreteToBox
from sb3_intsac.export import (
    ObservationNormalization,
    check_onnx,
    export_onnx,
    find_run_files,
    load_model,
    load_vec_normalize,
)

REPO = Path(__file__).resolve().parent.parent
TINY = dict(learning_starts=50, batch_size=32, buffer_size=500, seed=0, policy_kwargs=dict(net_arch=[32]))


class BoxObsEnv(gym.Env):
    """Box observations, any action space (the observation is random, so that the policy sees many)."""

    observation_space = spaces.Box(-3, 3, (4,), np.float32)

    def __init__(self, action_space):
        self.action_space = action_space

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self.np_random.uniform(-3, 3, 4).astype(np.float32), {}

    def step(self, action):
        assert self.action_space.contains(action), action
        return self.np_random.uniform(-3, 3, 4).astype(np.float32), 0.0, False, False, {}


def build(kind):
    if kind == "multidiscrete-start":  # padded logits (n = 2, 33, 5) and start offsets
        return IntegerSAC("MlpPolicy", BoxObsEnv(spaces.MultiDiscrete([2, 33, 5], start=[1, -16, 0])), **TINY)
    if kind == "discrete":  # categorical by default: the critic's input changes, the exported actor does not
        return IntegerSAC("MlpPolicy", "CartPole-v1", **TINY)
    if kind == "multibinary":
        return IntegerSAC("MlpPolicy", BoxObsEnv(spaces.MultiBinary(3)), **TINY)
    if kind == "box-n_bins":
        return IntegerSAC("MlpPolicy", "Pendulum-v1", **{**TINY, "policy_kwargs": dict(net_arch=[32], n_bins=17)})
    if kind == "tqc-multidiscrete":
        return IntegerTQC("MlpPolicy", BoxObsEnv(spaces.MultiDiscrete([2, 33, 5], start=[1, -16, 0])), **TINY)
    if kind == "crossq-box-n_bins":  # BatchRenorm layers in the actor: the graph must use their running statistics
        return IntegerCrossQ("MlpPolicy", "Pendulum-v1", **{**TINY, "policy_kwargs": dict(net_arch=[32], n_bins=17)})
    return SAC(IntegerSACPolicy, MultiDiscreteToBox(Discretize(gym.make("Pendulum-v1"), 9)), **TINY)


@pytest.mark.parametrize("kind", ["multidiscrete-start", "discrete", "box-n_bins", "multibinary"])
def test_onnx_flags_non_finite_observations(kind, tmp_path):
    """A NaN or infinite observation never comes out as a plausible action (predict raises for it)."""
    import onnxruntime

    model = build(kind)
    path = export_onnx(model, tmp_path / "policy.onnx")
    session = onnxruntime.InferenceSession(str(path))
    model.observation_space.seed(0)
    obs = np.stack([model.observation_space.sample() for _ in range(4)]).astype(np.float32)
    obs[1, 0], obs[2, -1], obs[3, 0] = np.nan, np.inf, -np.inf
    index, action, valid = session.run(["index", "action", "valid"], {"observation": obs})
    assert valid.tolist() == [True, False, False, False]
    assert (index[0] >= 0).all() and (index[1:] == -1).all()
    if np.issubdtype(action.dtype, np.integer):
        assert model.env_action_space.contains(action[0])
        assert not any(model.env_action_space.contains(a) for a in action[1:])
    else:
        assert np.isfinite(action[0]).all() and np.isnan(action[1:]).all()
    with pytest.raises(ValueError):
        model.predict(obs[1:2], deterministic=True)


@pytest.mark.parametrize(
    "kind",
    [
        "multidiscrete-start",
        "discrete",
        "box-n_bins",
        "sac-integer-box",
        "tqc-multidiscrete",
        "crossq-box-n_bins",
        "multibinary",
    ],
)
def test_onnx_matches_pytorch(kind, tmp_path):
    model = build(kind)
    model.learn(100)
    path = export_onnx(model, tmp_path / "policy.onnx")
    report = check_onnx(path, model, n_observations=1000)
    assert report["integer_mismatches"] == 0 and report["max_float_error"] == 0
    import onnxruntime

    session = onnxruntime.InferenceSession(str(path))
    model.observation_space.seed(3)
    obs = np.stack([model.observation_space.sample() for _ in range(200)])
    index, action = session.run(["index", "action"], {"observation": obs})
    assert index.dtype == np.int64 and (index >= 0).all() and (index < model.policy.nvec).all()
    assert len(np.unique(index, axis=0)) > 1  # the test sees different actions, not one constant
    if kind in ("multidiscrete-start", "discrete", "tqc-multidiscrete", "multibinary"):
        assert action.dtype == np.int64
        assert all(model.env_action_space.contains(a) for a in action)
        np.testing.assert_array_equal(action, model.predict(obs, deterministic=True)[0])


@pytest.fixture(scope="module")
def normalized_run(tmp_path_factory):
    """A tiny run of the launcher on Pendulum-v1 with --n-bins 9 and VecNormalize."""
    folder = tmp_path_factory.mktemp("export")
    args = [
        "--algo",
        "intsac",
        "--env",
        "Pendulum-v1",
        "-n",
        "300",
        "-f",
        "logs",
        "--seed",
        "0",
        "--num-threads",
        "1",
        "--eval-freq",
        "-1",
        "--n-bins",
        "9",
        "-params",
        "learning_starts:100",
        "policy_kwargs:dict(net_arch=[32])",
        "normalize:True",
    ]
    result = subprocess.run(
        [sys.executable, "-m", "sb3_intsac.train", *args], cwd=folder, capture_output=True, text=True, timeout=240
    )
    assert result.returncode == 0, result.stderr[-3000:]
    return folder / "logs" / "intsac" / "Pendulum-v1_1"


def test_command_line_on_a_normalized_run(normalized_run, tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "sb3_intsac.export", str(normalized_run), "--onnx", str(tmp_path / "policy.onnx")],
        capture_output=True,
        text=True,
        timeout=240,
    )
    assert result.returncode == 0, result.stderr[-3000:]
    assert "vecnormalize.pkl" in result.stdout and "integer mismatches: 0" in result.stdout

    model_path, stats_path = find_run_files(normalized_run)
    assert model_path.name == "Pendulum-v1.zip" and stats_path.name == "vecnormalize.pkl"
    model, normalization = load_model(model_path), load_vec_normalize(stats_path)
    assert normalization is not None and not np.allclose(normalization.mean, 0)
    # The statistics matter: the graph without them gives other actions on some observations.
    with pytest.raises(AssertionError, match="disagree"):
        check_onnx(export_onnx(model, tmp_path / "raw.onnx"), model, normalization)
    # The statistics are SB3's own: the same floats as VecNormalize.normalize_obs.
    vec_normalize = VecNormalize.load(str(stats_path), DummyVecEnv([lambda: gym.make("Pendulum-v1")]))
    obs = np.random.default_rng(0).uniform(-8, 8, (100, 3)).astype(np.float32)
    np.testing.assert_array_equal(normalization(obs), vec_normalize.normalize_obs(obs))


def test_docs_example_needs_only_onnxruntime_and_numpy(normalized_run, tmp_path):
    """The inference example of docs/export.md, run as written where torch cannot be imported."""
    text = (REPO / "docs" / "export.md").read_text()
    section = r"## Inference with onnxruntime and numpy only\n\n```python\n(.*?)```"
    example = re.search(section, text, re.DOTALL).group(1)
    assert len(example.strip().splitlines()) <= 10
    model, normalization = load_model(find_run_files(normalized_run)[0]), load_vec_normalize(find_run_files(normalized_run)[1])
    export_onnx(model, tmp_path / "policy.onnx", normalization)
    blocker = "import sys\nfor name in ('torch', 'stable_baselines3', 'gymnasium', 'sb3_intsac'):\n"
    blocker += "    sys.modules[name] = None\n"
    result = subprocess.run(
        [sys.executable, "-c", blocker + example],
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
        env={**os.environ, "PYTHONPATH": ""},
    )
    assert result.returncode == 0, result.stderr[-3000:]
    observation = np.array([[1.0, 0.0, 0.5]], dtype=np.float32)
    expected, _ = model.predict(normalization(observation), deterministic=True)
    printed = re.findall(r"-?\d+(?:\.\d+)?", result.stdout)
    assert float(printed[-1]) == pytest.approx(float(expected[0, 0]))


def test_errors(tmp_path):
    with pytest.raises(FileNotFoundError, match="no run folder or model"):
        find_run_files(tmp_path / "nothing")
    with pytest.raises(FileNotFoundError, match="not a run folder"):
        find_run_files(tmp_path)
    gaussian = SAC("MlpPolicy", "Pendulum-v1", **{**TINY, "learning_starts": 100})
    gaussian.save(tmp_path / "gaussian.zip")
    with pytest.raises(TypeError, match="export supports integer models.*policy SACPolicy"):
        load_model(tmp_path / "gaussian.zip")
    PPO("MlpPolicy", "CartPole-v1", n_steps=32, batch_size=32).save(tmp_path / "ppo.zip")
    (tmp_path / "corrupt.zip").write_bytes(b"PK\x03\x04 not really a zip")
    for name, message, code in (
        ("ppo.zip", "export supports integer models.*ActorCriticPolicy", 2),
        ("corrupt.zip", "not a readable SB3 model file", 2),
        ("none.zip", "no run folder", 2),
    ):
        result = subprocess.run(
            [sys.executable, "-m", "sb3_intsac.export", str(tmp_path / name), "--onnx", str(tmp_path / "x.onnx")],
            capture_output=True,
            text=True,
            timeout=120,
        )
        assert result.returncode == code and "Traceback" not in result.stderr, result.stderr
        assert re.search(f"^error: .*{message}", result.stderr, re.MULTILINE), result.stderr
    multi_obs = IntegerSAC("MultiInputPolicy", SimpleMultiObsEnv(), **TINY)
    with pytest.raises(TypeError, match="Box observation"):
        export_onnx(multi_obs, tmp_path / "multi.onnx")
    assert ObservationNormalization(np.zeros(2), np.ones(2), 0.0, 1.0)(np.array([3.0, -0.5])).tolist() == [1.0, -0.5]

"""The RL Zoo launchers (``python -m sb3_intsac.train`` / ``sb3_intsac.enjoy``), run as subprocesses like rl_zoo3's tests."""

import argparse
import importlib.util
import os
import re
import shutil
import signal
import site
import subprocess
import sys
import sysconfig
import threading
import venv
from pathlib import Path

import gymnasium as gym
import numpy as np
import optuna
import pytest
import yaml
from gymnasium import spaces
from rl_zoo3.hyperparams_opt import HYPERPARAMS_SAMPLER
from stable_baselines3 import PPO, SAC

from sb3_intsac import IntegerCrossQ, IntegerSAC, IntegerTQC, samplers, zoo
from sb3_intsac.common import DEFAULT_INITIAL_ENT_COEF
from sb3_intsac.family import ALGORITHMS, HYPERPARAMS_DIR

REPO = Path(__file__).resolve().parent.parent
ALGO_CLASSES = {"intsac": IntegerSAC, "sac": SAC, "ppo": PPO, "inttqc": IntegerTQC, "intcrossq": IntegerCrossQ}
# Tiny budgets: a few hundred steps, one small network, one thread
TINY = {
    "intsac": ["-params", "learning_starts:100", "policy_kwargs:dict(net_arch=[32])"],
    "sac": ["-params", "learning_starts:100", "policy_kwargs:dict(net_arch=[32])"],
    "inttqc": ["-params", "learning_starts:100", "policy_kwargs:dict(net_arch=[32])"],
    "intcrossq": ["-params", "learning_starts:100", "policy_kwargs:dict(net_arch=[32])"],
    "ppo": ["-params", "n_envs:1", "n_steps:64", "batch_size:32", "n_epochs:1", "policy_kwargs:dict(net_arch=[32])"],
}
TIMEOUT = 240


def run_module(module: str, *args: str, cwd: Path, python: str = sys.executable) -> subprocess.CompletedProcess:
    env = {**os.environ, "PYTHONUNBUFFERED": "1"}
    return subprocess.run([python, "-m", module, *args], cwd=cwd, env=env, capture_output=True, text=True, timeout=TIMEOUT)


def train(
    algo: str, env_id: str, log_folder: Path, *extra: str, n_timesteps: int = 200, params: list[str] | None = None
) -> subprocess.CompletedProcess:
    args = ["--algo", algo, "--env", env_id, "-n", str(n_timesteps), "-f", str(log_folder), "--seed", "0"]
    args += ["--num-threads", "1", "--eval-freq", "-1", *extra, *(TINY[algo] if params is None else params)]
    return run_module("sb3_intsac.train", *args, cwd=log_folder.parent)


def assert_ok(result: subprocess.CompletedProcess) -> None:
    assert result.returncode == 0, f"exit {result.returncode}\n{result.stdout[-3000:]}\n{result.stderr[-3000:]}"


def run_dir(log_folder: Path, algo: str, env_id: str, run_id: int = 1) -> Path:
    return log_folder / algo / f"{env_id}_{run_id}"


def saved_config(log_folder: Path, algo: str, env_id: str, name: str = "config.yml") -> dict:
    with open(run_dir(log_folder, algo, env_id) / env_id / name) as file:
        return dict(yaml.load(file, Loader=yaml.UnsafeLoader))


@pytest.fixture(scope="module")
def runs(tmp_path_factory) -> Path:
    """One tiny run per algorithm on Pendulum-v1 (intsac and ppo with --n-bins 9), shared by the tests below."""
    log_folder = tmp_path_factory.mktemp("runs") / "logs"
    for algo, extra in [("intsac", ["--n-bins", "9"]), ("sac", []), ("ppo", ["--n-bins", "9"])]:
        result = train(algo, "Pendulum-v1", log_folder, *extra)
        assert_ok(result)
        steps = 256 if algo == "ppo" else 200  # PPO trains whole rollouts
        assert f"Trained {algo} on Pendulum-v1 for {steps} steps; no evaluation (--eval-freq off)" in result.stdout
    return log_folder


def test_a_run_ends_on_its_last_evaluation(tmp_path: Path):
    result = train("intsac", "Pendulum-v1", tmp_path / "logs", "--n-bins", "9", "--eval-freq", "100", "--eval-episodes", "2")
    assert_ok(result)
    line = next(line for line in result.stdout.splitlines() if line.startswith("Trained intsac"))
    score = re.fullmatch(
        r"Trained intsac on Pendulum-v1 for 200 steps; last evaluation \(step 200, 2 episodes, "
        r"deterministic\): (-?[\d.]+) \+- ([\d.]+); the model goes to .*Pendulum-v1_1",
        line,
    )
    assert score is not None, line
    evaluations = np.load(run_dir(tmp_path / "logs", "intsac", "Pendulum-v1") / "evaluations.npz")
    assert float(score.group(1)) == pytest.approx(evaluations["results"][-1].mean(), abs=0.01)


@pytest.mark.parametrize("algo", ["intsac", "sac", "ppo"])
def test_train_leaves_loadable_model(runs: Path, algo: str):
    model = ALGO_CLASSES[algo].load(run_dir(runs, algo, "Pendulum-v1") / "Pendulum-v1.zip", device="cpu")
    assert model.num_timesteps >= 200
    config = saved_config(runs, algo, "Pendulum-v1")
    if algo == "sac":
        # The continuous baseline has no grid
        assert "n_bins" not in config
    else:
        assert config["n_bins"] == 9
        assert saved_config(runs, algo, "Pendulum-v1", "args.yml")["n_bins"] == 9


def test_n_bins_sets_the_grid_of_intsac(runs: Path, tmp_path: Path):
    model = IntegerSAC.load(run_dir(runs, "intsac", "Pendulum-v1") / "Pendulum-v1.zip", device="cpu")
    assert model.policy.nvec.tolist() == [9]
    observations = np.array([model.observation_space.sample() for _ in range(256)])
    actions, _ = model.predict(observations, deterministic=False)
    # The endpoint grid of Pendulum's [-2, 2] torque with 9 points
    grid = np.linspace(-2.0, 2.0, 9)
    assert np.abs(actions.reshape(-1, 1) - grid).min(axis=1).max() < 1e-5

    # Without --n-bins: 17 points (the default), recorded in the config too
    log_folder = tmp_path / "logs"
    assert_ok(train("intsac", "Pendulum-v1", log_folder, n_timesteps=110))
    model = IntegerSAC.load(run_dir(log_folder, "intsac", "Pendulum-v1") / "Pendulum-v1.zip", device="cpu")
    assert model.policy.nvec.tolist() == [17]
    assert saved_config(log_folder, "intsac", "Pendulum-v1")["n_bins"] == 17


def test_n_bins_discretizes_ppo(runs: Path):
    model = PPO.load(run_dir(runs, "ppo", "Pendulum-v1") / "Pendulum-v1.zip", device="cpu")
    assert model.action_space == spaces.MultiDiscrete([9])
    assert saved_config(runs, "ppo", "Pendulum-v1")["env_wrapper"] == [{"sb3_intsac.wrappers.Discretize": {"n_bins": 9}}]


@pytest.mark.parametrize("algo", ["intsac", "ppo"])
def test_enjoy_evaluates_a_run(runs: Path, algo: str):
    result = run_module(
        "sb3_intsac.enjoy", "--algo", algo, "--env", "Pendulum-v1", "-f", str(runs), "--no-render", "-n", "400",
        cwd=runs.parent,
    )  # fmt: skip
    assert_ok(result)
    # 400 steps of Pendulum's 200-step episodes: two whole episodes, each within Pendulum's reward range
    episodes = re.search(r"^(\d+) Episodes$", result.stdout, re.M)
    mean = re.search(r"^Mean reward: (-?\d+\.\d+) \+/- (\d+\.\d+)$", result.stdout, re.M)
    assert episodes and int(episodes.group(1)) == 2, result.stdout[-2000:]
    assert mean and -16.3 * 200 <= float(mean.group(1)) <= 0 and float(mean.group(2)) >= 0, result.stdout[-2000:]


def test_enjoy_loads_without_a_replay_buffer(runs: Path):
    path = run_dir(runs, "intsac", "Pendulum-v1") / "Pendulum-v1.zip"
    trained, enjoyed = IntegerSAC.load(path, device="cpu"), zoo.EnjoyLoader(IntegerSAC).load(path, device="cpu")
    assert type(enjoyed) is IntegerSAC and enjoyed.replay_buffer.buffer_size == 1 < trained.replay_buffer.buffer_size
    obs = np.zeros((4, 3), dtype=np.float32)
    assert np.array_equal(enjoyed.predict(obs, deterministic=True)[0], trained.predict(obs, deterministic=True)[0])


@pytest.mark.parametrize("algo", ["intsac", "ppo"])
def test_continue_training_keeps_the_models_grid(runs: Path, tmp_path: Path, algo: str):
    trained = run_dir(runs, algo, "Pendulum-v1") / "Pendulum-v1.zip"  # trained with --n-bins 9
    result = train(algo, "Pendulum-v1", tmp_path / "other", "-i", str(trained), "--n-bins", "5", n_timesteps=300)
    assert result.returncode == 2
    assert "trained on a grid of 9 points; drop --n-bins or give --n-bins 9" in result.stderr
    assert not (tmp_path / "other").exists() or not list((tmp_path / "other").rglob("*.zip"))
    # Without --n-bins the model's grid is used (not the default 17) and recorded
    result = train(algo, "Pendulum-v1", tmp_path / "same", "-i", str(trained), n_timesteps=300)
    assert_ok(result)
    assert "into 9 bins per dimension (the grid of the model being continued)" in result.stdout
    assert saved_config(tmp_path / "same", algo, "Pendulum-v1")["n_bins"] == 9


def test_continue_training_goes_on_where_the_saved_model_stopped(tmp_path: Path):
    first, continued = tmp_path / "first", tmp_path / "continued"
    assert_ok(train("intsac", "Pendulum-v1", first, "--n-bins", "9", "--save-replay-buffer", n_timesteps=200))
    trained_path = run_dir(first, "intsac", "Pendulum-v1") / "Pendulum-v1.zip"
    trained = IntegerSAC.load(trained_path, device="cpu")
    result = train(
        "intsac", "Pendulum-v1", continued, "-i", str(trained_path), "--n-bins", "9", "--save-replay-buffer", n_timesteps=350
    )
    assert_ok(result)
    assert "Loading replay buffer" in result.stdout and "Continuing training at step 200 of 350" in result.stdout
    folder = run_dir(continued, "intsac", "Pendulum-v1")
    model = IntegerSAC.load(folder / "Pendulum-v1.zip", device="cpu")
    assert model.policy.nvec.tolist() == [9]
    # 150 more steps, one gradient step each (rl_zoo3 alone would restart at 0 and train 350)
    assert model.num_timesteps == 350 and model._n_updates == trained._n_updates + 150
    assert model._current_progress_remaining == pytest.approx(0.0)  # the schedule ran over the 350 steps
    model.load_replay_buffer(folder / "replay_buffer.pkl")
    assert model.replay_buffer.size() == 350  # the saved transitions, then the new ones

    # A budget the model has already trained: said, and nothing trained
    result = train("intsac", "Pendulum-v1", tmp_path / "again", "-i", str(trained_path), "--n-bins", "9", n_timesteps=150)
    assert_ok(result)
    assert "nothing to train" in result.stdout
    again = IntegerSAC.load(run_dir(tmp_path / "again", "intsac", "Pendulum-v1") / "Pendulum-v1.zip", device="cpu")
    assert again.num_timesteps == 200 and again._n_updates == trained._n_updates

    # Saved without its replay buffer: a fresh warm-up of learning_starts (100) steps before any gradient step
    alone = tmp_path / "alone"
    alone.mkdir()
    shutil.copy(trained_path, alone / "Pendulum-v1.zip")
    result = train(
        "intsac", "Pendulum-v1", tmp_path / "no_buffer", "-i", str(alone / "Pendulum-v1.zip"), "--n-bins", "9", n_timesteps=350
    )
    assert_ok(result)
    assert result.stdout.count("a fresh warm-up of 100 steps") == 1
    model = IntegerSAC.load(run_dir(tmp_path / "no_buffer", "intsac", "Pendulum-v1") / "Pendulum-v1.zip", device="cpu")
    assert model.num_timesteps == 350 and model._n_updates == trained._n_updates + 50  # steps 301 to 350
    assert model.learning_starts == 100  # the warm-up was this run's only


def test_env_without_entry_uses_default(tmp_path: Path):
    # MountainCar-v0 has no entry in intsac.yml (CartPole-v1 has one, for the classic benchmark), and a Discrete
    # action space (no n_bins)
    assert "MountainCar-v0" not in yaml.safe_load((HYPERPARAMS_DIR / "intsac.yml").read_text())
    log_folder = tmp_path / "logs"
    result = train("intsac", "MountainCar-v0", log_folder, "--n-bins", "9", n_timesteps=150)
    assert_ok(result)
    assert "Using 'default' hyperparameters" in result.stdout
    model = IntegerSAC.load(run_dir(log_folder, "intsac", "MountainCar-v0") / "MountainCar-v0.zip", device="cpu")
    assert model.policy.nvec.tolist() == [3]
    assert "n_bins" not in saved_config(log_folder, "intsac", "MountainCar-v0")


@pytest.mark.parametrize("flag, expected", [(["--categorical", "none"], ()), ([], (0,))])
def test_categorical_flag(tmp_path: Path, flag: list[str], expected: tuple[int, ...]):
    """--categorical reaches the constructor and config.yml; CartPole's Discrete action defaults to categorical."""
    log_folder = tmp_path / "logs"
    assert_ok(train("intsac", "CartPole-v1", log_folder, *flag, n_timesteps=150))
    model = IntegerSAC.load(run_dir(log_folder, "intsac", "CartPole-v1") / "CartPole-v1.zip", device="cpu")
    assert model.policy.categorical == expected
    assert saved_config(log_folder, "intsac", "CartPole-v1").get("categorical") == (False if flag else None)


@pytest.mark.parametrize(
    "algo, flag, message",
    [
        ("sac", ["--categorical", "all"], "--categorical: sac has no integer critic input"),
        ("intsac", ["--categorical", "first"], "argument --categorical: expected all, none or dimension indices"),
    ],
)
def test_categorical_flag_errors(tmp_path: Path, algo: str, flag: list[str], message: str):
    result = train(algo, "Pendulum-v1", tmp_path / "logs", *flag, n_timesteps=150)
    assert result.returncode != 0 and message in result.stderr + result.stdout


@pytest.mark.parametrize("ent_coef_mode, gumbel_rao_samples, n_steps", [("fixed", 1, 1), ("auto", 8, 4)])
def test_search_space_reaches_the_constructor(ent_coef_mode, gumbel_rao_samples, n_steps):
    values = dict(
        one_minus_gamma=0.01,
        learning_rate=3e-4,
        batch_size_pow=6,
        buffer_size=10_000,
        train_freq=4,
        learning_starts=500,
        tau=0.01,
        net_arch="small",
        ent_coef_mode=ent_coef_mode,
        gumbel_temperature=0.5,
        gumbel_rao_samples=gumbel_rao_samples,
        n_steps=n_steps,
        ent_coef=0.02,
        target_entropy_fraction=0.2,
    )
    kwargs = samplers.sample_intsac_params(optuna.trial.FixedTrial(values), 1, 1, {})
    assert kwargs["policy_kwargs"] == dict(net_arch=[64, 64], gumbel_temperature=0.5, gumbel_rao_samples=gumbel_rao_samples)
    assert kwargs["ent_coef"] == (0.02 if ent_coef_mode == "fixed" else "auto")
    assert kwargs.get("target_entropy_fraction") == (0.2 if ent_coef_mode == "auto" else None)
    kwargs["policy_kwargs"]["n_bins"] = 5  # the launcher adds --n-bins
    model = IntegerSAC("MlpPolicy", "Pendulum-v1", **kwargs)
    assert model.actor.action_dist.gumbel_rao_samples == gumbel_rao_samples and model.batch_size == 64
    assert model.learning_starts == 500
    # an n-step trial trains on SB3's n-step buffer: its discount for a full window is gamma ** n
    assert model.n_steps == n_steps and (type(model.replay_buffer).__name__ == "NStepReplayBuffer") == (n_steps > 1)


@pytest.mark.parametrize("algo", ["inttqc", "intcrossq"])
def test_the_sac_family_trains_enjoys_and_exports(tmp_path: Path, algo: str):
    """``--algo inttqc`` / ``intcrossq``: the YAML entry, --n-bins, the saved model, enjoy and the ONNX export."""
    log_folder = tmp_path / "logs"
    assert_ok(train(algo, "Pendulum-v1", log_folder, "--n-bins", "5"))
    model = ALGO_CLASSES[algo].load(run_dir(log_folder, algo, "Pendulum-v1") / "Pendulum-v1.zip", device="cpu")
    assert model.policy.nvec.tolist() == [5] and model.num_timesteps == 200
    assert saved_config(log_folder, algo, "Pendulum-v1")["n_bins"] == 5
    assert model.lr_schedule(1.0) == pytest.approx(1e-3)  # rl_zoo3's TQC / CrossQ Pendulum settings
    result = run_module("sb3_intsac.enjoy", "--algo", algo, "--env", "Pendulum-v1", "-f", str(log_folder),
                        "--no-render", "-n", "300", cwd=tmp_path)  # fmt: skip
    assert_ok(result)
    assert "Mean reward" in result.stdout
    pytest.importorskip("onnxruntime")
    result = run_module(
        "sb3_intsac.export",
        str(run_dir(log_folder, algo, "Pendulum-v1")),
        "--onnx",
        str(tmp_path / "policy.onnx"),
        "--n-check",
        "200",
        cwd=tmp_path,
    )
    assert_ok(result)
    assert "onnxruntime matches PyTorch on 200 observations (integer mismatches: 0" in result.stdout


@pytest.mark.parametrize("algo", ["inttqc", "intcrossq"])
def test_the_families_search_spaces_reach_the_constructor(algo: str):
    values = dict(
        one_minus_gamma=0.01,
        learning_rate=3e-4,
        batch_size_pow=6,
        buffer_size=10_000,
        train_freq=4,
        learning_starts=500,
        tau=0.01,
        net_arch="small",
        ent_coef_mode="auto",
        gumbel_temperature=0.5,
        gumbel_rao_samples=1,
        target_entropy_fraction=0.2,
        n_quantiles=10,
        top_quantiles_to_drop_per_net=3,
        policy_delay=1,
        n_steps=2,
    )
    kwargs = ALGORITHMS[algo].sampler(optuna.trial.FixedTrial(values), 1, 1, {})
    kwargs["policy_kwargs"]["n_bins"] = 5  # the launcher adds --n-bins
    model = ALGO_CLASSES[algo]("MlpPolicy", "Pendulum-v1", **kwargs)
    assert model.batch_size == 64 and model.learning_starts == 500 and model.gradient_steps == 4
    assert model.actor.action_dist.gumbel_temperature == 0.5 and model.replay_buffer.n_steps == 2
    if algo == "inttqc":
        assert model.top_quantiles_to_drop_per_net == 3 and model.critic.n_quantiles == 10
        assert model.tau == 0.01
    else:
        assert model.policy_delay == 1 and "tau" not in kwargs  # CrossQ has no target networks


@pytest.mark.parametrize("algo", ["intsac", "ppo"])
@pytest.mark.parametrize("normalize", samplers.NORMALIZE_CHOICES)
def test_search_chooses_the_observation_normalization(tmp_path: Path, algo, normalize):
    """Every algorithm's trial draws `normalize`; the envs of that trial are built with it."""
    from stable_baselines3.common.vec_env import VecNormalize

    zoo.register_algorithm()
    manager = zoo.IntegerExperimentManager(
        argparse.Namespace(n_bins=5),
        algo,
        "Pendulum-v1",
        str(tmp_path),
        n_timesteps=100,
        optimize_hyperparameters=True,
        verbose=0,
    )
    assert manager.setup_experiment() is None  # rl_zoo3 builds no model when optimizing
    rl_zoo3_sampler = HYPERPARAMS_SAMPLER[algo]
    trial = optuna.trial.FixedTrial({**_rl_zoo3_trial_values(rl_zoo3_sampler), "normalize": normalize})
    sampled = manager._sampler()(trial, 1, 1, {"using_her_replay_buffer": False, "her_kwargs": {}})
    env, eval_env = manager.create_envs(1, no_log=True), manager.create_envs(1, eval_env=True)
    if not normalize:
        assert not isinstance(env, VecNormalize) and not isinstance(eval_env, VecNormalize)
    else:
        assert isinstance(env, VecNormalize) and isinstance(eval_env, VecNormalize)
        assert env.norm_obs and env.norm_reward == (normalize is True) and not eval_env.norm_reward
        assert env.gamma == pytest.approx(sampled["gamma"])
    if algo == "intsac":
        assert sampled["policy_kwargs"]["n_bins"] == 5  # --n-bins survives the sampled policy_kwargs
    env.close()
    eval_env.close()


@pytest.mark.parametrize("algo", ["intsac", "ppo"])
def test_discount_range_is_searched_for_every_algorithm(tmp_path: Path, algo):
    """--discount-range moves the sampler's one_minus_gamma to [1 - HIGH, 1 - LOW], log-uniform as before."""
    zoo.register_algorithm()
    args = argparse.Namespace(n_bins=5, discount_range=(0.8, 0.9))
    manager = zoo.IntegerExperimentManager(
        args, algo, "Pendulum-v1", str(tmp_path), n_timesteps=100, optimize_hyperparameters=True, verbose=0
    )
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    extra = {"using_her_replay_buffer": False, "her_kwargs": {}}
    gammas = []
    for _ in range(20):
        trial = study.ask()
        sampled = manager._sampler()(trial, 1, 1, extra)
        distribution = trial.distributions["one_minus_gamma"]
        assert (distribution.low, distribution.high, distribution.log) == (pytest.approx(0.1), pytest.approx(0.2), True)
        assert sampled["gamma"] == pytest.approx(1 - trial.params["one_minus_gamma"])
        gammas.append(sampled["gamma"])
    assert 0.8 <= min(gammas) < 0.83 and 0.87 < max(gammas) <= 0.9  # the whole range, nothing outside it


@pytest.mark.parametrize("n_timesteps", [0, -5])
def test_a_budget_below_one_is_refused(tmp_path: Path, n_timesteps: int):
    """rl_zoo3 would read it as "the entry's budget" (1e6 steps on PyBullet) and train that."""
    result = train("intsac", "Pendulum-v1", tmp_path / "logs", n_timesteps=n_timesteps)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert f"-n/--n-timesteps: must be at least 1, not {n_timesteps}" in result.stderr
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize("extra, expected", [
    (["-optimize", "--discount-range", "0.9", "0.8"], "--discount-range 0.9 0.8: expected 0 < LOW < HIGH < 1"),
    (["--discount-range", "0.8", "0.9"], "--discount-range: only with -optimize"),
])  # fmt: skip
def test_discount_range_is_checked(tmp_path: Path, extra: list[str], expected: str):
    result = train("intsac", "Pendulum-v1", tmp_path / "logs", *extra)
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert expected in result.stderr
    assert not (tmp_path / "logs").exists()


def _rl_zoo3_trial_values(sampler) -> dict:
    """Values for every parameter ``sampler`` asks, drawn by a seeded study."""
    study = optuna.create_study(sampler=optuna.samplers.RandomSampler(seed=0))
    trial = study.ask()
    sampler(trial, 1, 1, {"using_her_replay_buffer": False, "her_kwargs": {}})
    return dict(trial.params)


def test_optimize_with_storage(tmp_path: Path):
    log_folder = tmp_path / "logs"
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    optimize = ["-optimize", "--n-trials", "2", "--n-evaluations", "1", "--eval-episodes", "1", "--pruner", "none"]
    optimize += ["--storage", storage, "--study-name", "tiny", "--no-optim-plots", "--n-bins", "5"]
    optimize += ["--optimization-log-path", str(tmp_path / "trials")]
    assert_ok(train("intsac", "Pendulum-v1", log_folder, *optimize))

    study = optuna.load_study(study_name="tiny", storage=storage)
    trials = [trial for trial in study.trials if trial.state == optuna.trial.TrialState.COMPLETE]
    assert len(trials) == 2
    for trial in trials:
        # Every trial keeps the --n-bins grid, whatever policy_kwargs the sampler drew
        model = IntegerSAC.load(tmp_path / "trials" / f"trial_{trial.number}" / "best_model.zip", device="cpu")
        assert model.policy.nvec.tolist() == [5]
        assert model.policy.gumbel_temperature == pytest.approx(trial.params["gumbel_temperature"])
        assert model.actor.action_dist.gumbel_rao_samples == trial.params["gumbel_rao_samples"]
        auto = f"auto_{DEFAULT_INITIAL_ENT_COEF}"  # "auto" starts at the project's initial temperature
        assert model.ent_coef == (auto if trial.params["ent_coef_mode"] == "auto" else trial.params["ent_coef"])

    # Train with the hyperparameters of one trial (rl_zoo3's --trial-id, through the intsac converter;
    # no policy_kwargs in -params, which would replace the trial's)
    trial = trials[1]
    result = train("intsac", "Pendulum-v1", tmp_path / "from_trial", "--storage", storage, "--study-name", "tiny",
                   "--trial-id", str(trial.number), "--n-bins", "5", n_timesteps=100,
                   params=["-params", "learning_starts:100"])  # fmt: skip
    assert_ok(result)
    model = IntegerSAC.load(run_dir(tmp_path / "from_trial", "intsac", "Pendulum-v1") / "Pendulum-v1.zip", device="cpu")
    assert model.policy.nvec.tolist() == [5]
    assert model.policy.gumbel_temperature == pytest.approx(trial.params["gumbel_temperature"])
    assert model.actor.action_dist.gumbel_rao_samples == trial.params["gumbel_rao_samples"]
    assert model.batch_size == 2 ** trial.params["batch_size_pow"]
    # The trial's observation normalization is used too (rl_zoo3 saves its statistics beside the model)
    saved_stats = run_dir(tmp_path / "from_trial", "intsac", "Pendulum-v1") / "Pendulum-v1" / "vecnormalize.pkl"
    assert saved_stats.exists() == bool(trial.params["normalize"])


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM], ids=["sigint", "sigterm"])
def test_sigint_or_sigterm_saves_the_model(tmp_path: Path, signum: signal.Signals):
    """Ctrl-C, and the SIGTERM of timeout, Slurm, docker stop and systemd: the run's model is saved either way."""
    log_folder = tmp_path / "logs"
    args = ["--algo", "intsac", "--env", "Pendulum-v1", "-n", "1000000", "-f", str(log_folder), "--seed", "0"]
    args += ["--num-threads", "1", "--eval-freq", "-1", "--log-interval", "1", *TINY["intsac"]]
    process = subprocess.Popen(
        [sys.executable, "-m", "sb3_intsac.train", *args],
        cwd=tmp_path,
        env={**os.environ, "PYTHONUNBUFFERED": "1"},
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
        # a shell without job control starts background commands with SIGINT ignored, which the child would
        # inherit (and Python then installs no KeyboardInterrupt handler): give it the default, as a terminal does
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    watchdog = threading.Timer(TIMEOUT, process.kill)
    watchdog.start()
    try:
        output = []
        assert process.stdout is not None
        for line in process.stdout:
            output.append(line)
            # The first log table is printed at the end of the first episode, inside model.learn()
            if "total_timesteps" in line:
                process.send_signal(signum)
                break
        output.append(process.stdout.read())
        returncode = process.wait()
    finally:
        watchdog.cancel()
    assert returncode == 0, "".join(output)[-3000:]
    model = IntegerSAC.load(run_dir(log_folder, "intsac", "Pendulum-v1") / "Pendulum-v1.zip", device="cpu")
    assert 200 <= model.num_timesteps < 1_000_000
    if signum == signal.SIGTERM:
        assert f"SIGTERM: training stopped at step {model.num_timesteps}" in "".join(output)


@pytest.mark.parametrize(
    "args, expected",
    [
        (["--algo", "intsak", "--env", "Pendulum-v1"], ["invalid choice: 'intsak'", "'intsac'", "'sac'", "'ppo'"]),
        (["--algo", "intsac", "--env", "Pendulm-v1"], ["unknown environment 'Pendulm-v1'", "Pendulum-v1", "CartPole-v1"]),
    ],
)
def test_unknown_algo_or_env_lists_the_choices(tmp_path: Path, args: list[str], expected: list[str]):
    result = run_module("sb3_intsac.train", *args, "-f", str(tmp_path / "logs"), cwd=tmp_path)
    assert result.returncode == 2
    for text in expected:
        assert text in result.stderr
    assert not (tmp_path / "logs").exists()


@pytest.mark.parametrize(
    "content, expected",
    [
        (
            "Pendulum-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\n  learning_rat: 0.001\n",
            ["'learning_rat'", "'Pendulum-v1'", "learning_rate"],
        ),
        (
            "Pendulum-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\n  policy_kwargs: 'dict(net_arch=[32]'\n",
            ["'policy_kwargs'"],
        ),
        ("default:\n  n_timesteps: 100\n  policy: MlpPolicy\n  learning_rate: fast\n", ["'learning_rate'", "'default'"]),
        ("Pendulum-v1:\n  n_timesteps: 100\n   policy: MlpPolicy\n", ["line 3"]),
        ("Pendulum-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\n  batch_size: large\n",
         ["'batch_size'", "'large'", "expected an integer"]),
        ("Pendulum-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\n  gamma: 1.5\n",
         ["'gamma'", "1.5", "expected a value in (0, 1]"]),
        ("Pendulum-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\n  learning_starts: -5\n",
         ["'learning_starts'", "expected a value in [0, inf]"]),
    ],
    ids=["unknown key", "bad policy_kwargs", "bad schedule", "syntax error", "batch size not a number",
         "gamma out of range", "negative learning_starts"],
)  # fmt: skip
def test_malformed_yaml_names_file_and_key(tmp_path: Path, content: str, expected: list[str]):
    config = tmp_path / "broken.yml"
    config.write_text(content)
    result = run_module("sb3_intsac.train", "--algo", "intsac", "--env", "Pendulum-v1", "-conf", str(config),
                        "-f", str(tmp_path / "logs"), cwd=tmp_path)  # fmt: skip
    assert result.returncode == 2
    assert "Traceback" not in result.stderr
    for text in [str(config), *expected]:
        assert text in result.stderr


@pytest.mark.parametrize("algo", zoo.OWN_ALGOS)
def test_shipped_hyperparams(algo: str):
    path = HYPERPARAMS_DIR / f"{algo}.yml"
    # The top-level hyperparams/ is the same file (a link), not a copy that can drift
    assert (REPO / "hyperparams" / f"{algo}.yml").resolve() == path.resolve()
    zoo.register_algorithm()
    with open(path) as file:
        hyperparams_dict = yaml.safe_load(file)
    for env_id in ["default", "Pendulum-v1", "ReacherBulletEnv-v0", "HopperBulletEnv-v0",
                   "HalfCheetahBulletEnv-v0", "Walker2DBulletEnv-v0"]:  # fmt: skip
        entry = hyperparams_dict[env_id]
        zoo.check_entry(dict(entry), algo)
        assert not {"use_sde", "sde_sample_freq"} & set(entry)
        policy_kwargs = zoo.evaluate_policy_kwargs(entry.get("policy_kwargs", {}))
        assert not {"log_std_init", "use_expln"} & set(policy_kwargs)
    if algo != "sac":
        # The PowerGym ids are registered by the launcher and have entries of their own
        zoo.import_env_packages()
        for env_id in ["PowerGym-13Bus-v0", "PowerGym-34Bus-v0", "PowerGym-123Bus-v0", "PowerGym-8500Node-v0"]:
            assert env_id in gym.registry
            zoo.check_entry(dict(hyperparams_dict[env_id]), algo)
    if algo != "ppo":
        reference_temperatures = {"ReacherBulletEnv-v0": 0.005, "HopperBulletEnv-v0": 0.05,
                                  "HalfCheetahBulletEnv-v0": 0.02, "Walker2DBulletEnv-v0": 0.06}  # fmt: skip
        for env_id, ent_coef in reference_temperatures.items():
            assert hyperparams_dict[env_id]["ent_coef"] == ent_coef


def test_installed_wheel_trains_from_outside_the_repo(tmp_path: Path):
    # Build the wheel, install it without its dependencies into a fresh venv that sees this interpreter's
    # packages (no download), and train from a directory that is not the repository.
    # Build with the installed setuptools when there is one (no download), else in pip's isolated env.
    isolation = ["--no-build-isolation"] if importlib.util.find_spec("setuptools") else []
    subprocess.run(
        [sys.executable, "-m", "pip", "wheel", "--no-deps", *isolation, "-w", str(tmp_path / "dist"), str(REPO)],
        check=True, capture_output=True, timeout=TIMEOUT,
    )  # fmt: skip
    (wheel,) = (tmp_path / "dist").glob("sb3_intsac-*.whl")
    environment = tmp_path / "venv"
    venv.create(environment, with_pip=False)
    python = str(environment / "bin" / "python")
    site_packages = subprocess.run(
        [python, "-c", "import sysconfig; print(sysconfig.get_paths()['purelib'])"], check=True, capture_output=True, text=True
    ).stdout.strip()
    # This interpreter's packages, as plain path lines (a .pth line is not processed for further .pth files,
    # so an editable install of sb3_intsac here does not leak into the venv)
    outer = [*site.getsitepackages(), sysconfig.get_paths()["purelib"]]
    Path(site_packages, "outer.pth").write_text("\n".join(outer) + "\n")
    subprocess.run(
        [sys.executable, "-m", "pip", "--python", python, "install", "--no-deps", "--no-index", str(wheel)],
        check=True, capture_output=True, timeout=TIMEOUT,
    )  # fmt: skip

    workdir = tmp_path / "elsewhere"
    workdir.mkdir()
    args = ["--algo", "intsac", "--env", "Pendulum-v1", "-n", "100", "-f", "logs", "--seed", "0", "--num-threads", "1"]
    result = run_module("sb3_intsac.train", *args, "--eval-freq", "-1", cwd=workdir, python=python)
    assert_ok(result)
    # The YAML came from the installed package, not from the repository
    assert f"Loading hyperparameters from: {site_packages}" in result.stdout
    assert (workdir / "logs" / "intsac" / "Pendulum-v1_1" / "Pendulum-v1.zip").is_file()
    shutil.rmtree(environment)


def test_bullet_entry_trains(tmp_path: Path):
    # The shipped HopperBulletEnv-v0 entry as it is (warm-up only: learning_starts is 10000)
    pytest.importorskip("pybullet_envs_gymnasium")
    log_folder = tmp_path / "logs"
    assert_ok(train("intsac", "HopperBulletEnv-v0", log_folder, n_timesteps=100, params=[]))
    model = IntegerSAC.load(run_dir(log_folder, "intsac", "HopperBulletEnv-v0") / "HopperBulletEnv-v0.zip", device="cpu")
    assert model.policy.nvec.tolist() == [17, 17, 17]
    assert model.ent_coef == 0.05
    assert model.policy.net_arch == [400, 300]


@pytest.mark.parametrize("algo", ["intsac", "ppo"])
def test_tuned_powergym_entry_reaches_the_model(tmp_path: Path, powergym_data_env: Path, algo: str):
    # The shipped (tuned) 13Bus entry as it is, through the launcher: every tuned key is in the saved model
    from stable_baselines3 import PPO

    log_folder = tmp_path / "logs"
    assert_ok(train(algo, "PowerGym-13Bus-v0", log_folder, n_timesteps=48, params=[]))
    entry = yaml.safe_load((HYPERPARAMS_DIR / f"{algo}.yml").read_text())["PowerGym-13Bus-v0"]
    model = (IntegerSAC if algo == "intsac" else PPO).load(
        run_dir(log_folder, algo, "PowerGym-13Bus-v0") / "PowerGym-13Bus-v0.zip", device="cpu"
    )
    policy_kwargs = zoo.evaluate_policy_kwargs(entry["policy_kwargs"])
    if algo == "intsac":
        assert model.actor.action_dist.gumbel_temperature == policy_kwargs["gumbel_temperature"]
        assert model.policy.net_arch == policy_kwargs["net_arch"] and model.ent_coef == entry["ent_coef"]
        assert model.replay_buffer.buffer_size == entry["buffer_size"]
    else:
        assert model.policy.net_arch == policy_kwargs["net_arch"] and model.n_epochs == entry["n_epochs"]
        assert model.ent_coef == entry["ent_coef"] and model.gae_lambda == entry["gae_lambda"]
    normalized = (run_dir(log_folder, algo, "PowerGym-13Bus-v0") / "PowerGym-13Bus-v0" / "vecnormalize.pkl").exists()
    assert normalized == bool(entry.get("normalize", False))
    for key in ("learning_starts", "tau", "n_steps", "batch_size", "gamma", "max_grad_norm"):
        if key in entry:
            assert getattr(model, key) == entry[key], key
    assert model.lr_schedule(0.5) == entry["learning_rate"]  # rl_zoo3 makes it a constant schedule


@pytest.mark.parametrize(
    "algo, entry, n_bins_argument, expected",
    [
        ("intsac", {}, None, 17),
        ("intsac", {"n_bins": 5}, None, 5),
        ("intsac", {"n_bins": 5}, 9, 9),
        ("intsac", {"policy_kwargs": "dict(net_arch=[32], n_bins=7)"}, None, 7),
        ("sac", {"n_bins": 5}, 9, None),
        ("ppo", {"n_bins": 5}, 9, 9),
        # A reused config.yml lists the wrapper: it is replaced, not stacked
        ("ppo", {"n_bins": 5, "env_wrapper": [{zoo.DISCRETIZE_WRAPPER: {"n_bins": 5}}]}, None, 5),
        ("ppo", {"n_bins": 5, "env_wrapper": [{zoo.DISCRETIZE_WRAPPER: {"n_bins": 5}}]}, 9, 9),
    ],
)
def test_n_bins_precedence(tmp_path: Path, algo: str, entry: dict, n_bins_argument, expected):
    # --n-bins, else the entry's n_bins, else 17; never left for the constructor
    zoo.register_algorithm()
    entry = {"n_timesteps": 100, "policy": "MlpPolicy", "policy_kwargs": "dict(net_arch=[32])", **entry}
    config = tmp_path / "entry.yml"
    config.write_text(yaml.safe_dump({"Pendulum-v1": entry}))
    manager = zoo.IntegerExperimentManager(
        argparse.Namespace(n_bins=n_bins_argument), algo, "Pendulum-v1", str(tmp_path / "logs"), config=str(config)
    )
    hyperparams, saved_hyperparams = manager.read_hyperparameters()
    assert "n_bins" not in hyperparams
    assert saved_hyperparams.get("n_bins") == expected
    if algo == "intsac":
        assert hyperparams["policy_kwargs"] == {"net_arch": [32], "n_bins": expected}
    elif algo == "ppo":
        assert hyperparams["env_wrapper"] == [{zoo.DISCRETIZE_WRAPPER: {"n_bins": expected}}]
    else:
        assert hyperparams["policy_kwargs"] == "dict(net_arch=[32])"


def test_nvec_in_policy_kwargs_is_kept(tmp_path: Path):
    zoo.register_algorithm()
    config = tmp_path / "entry.yml"
    entry = {"n_timesteps": 100, "policy": "MlpPolicy", "policy_kwargs": {"nvec": [5]}}
    config.write_text(yaml.safe_dump({"Pendulum-v1": entry}))
    for n_bins_argument in (None, 9):
        args = argparse.Namespace(n_bins=n_bins_argument)
        manager = zoo.IntegerExperimentManager(args, "intsac", "Pendulum-v1", str(tmp_path / "logs"), config=str(config))
        if n_bins_argument is None:
            hyperparams, saved_hyperparams = manager.read_hyperparameters()
            assert hyperparams["policy_kwargs"] == {"nvec": [5]}
            assert "n_bins" not in saved_hyperparams
        else:
            with pytest.raises(zoo.HyperparameterError, match="nvec"):
                manager.read_hyperparameters()


def test_errors_end_in_one_error_line_not_a_traceback(tmp_path: Path):
    import socket

    with socket.socket() as s:  # a port nobody listens on: the machine is "offline"
        s.bind(("127.0.0.1", 0))
        offline = f"http://127.0.0.1:{s.getsockname()[1]}/"
    env = {**os.environ, "XDG_CACHE_HOME": str(tmp_path / "cache"), "SB3_INTSAC_POWERGYM_URL": offline}
    env.pop("SB3_INTSAC_POWERGYM_DATA", None)
    result = subprocess.run([sys.executable, "-m", "sb3_intsac.train", "--algo", "intsac", "--env", "PowerGym-13Bus-v0",
                             "-n", "100", "-f", str(tmp_path / "logs")], cwd=tmp_path, env=env, capture_output=True,
                            text=True, timeout=TIMEOUT)  # fmt: skip
    assert result.returncode == 1 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert "error: could not download PowerGym data" in result.stderr and "SB3_INTSAC_POWERGYM_DATA" in result.stderr
    result = run_module(
        "sb3_intsac.enjoy",
        "--algo",
        "intsac",
        "--env",
        "Pendulum-v1",
        "-f",
        str(tmp_path / "none"),
        "--no-render",
        cwd=tmp_path,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert "error: The " in result.stderr and "folder was not found" in result.stderr
    (tmp_path / "empty" / "intsac").mkdir(parents=True)
    result = run_module(
        "sb3_intsac.enjoy",
        "--algo",
        "intsac",
        "--env",
        "Pendulum-v1",
        "-f",
        str(tmp_path / "empty"),
        "--no-render",
        "--exp-id",
        "3",
        cwd=tmp_path,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr
    assert "Pendulum-v1_3 folder was not found" in result.stderr
    # A missing or corrupt model file, for -i and for enjoy
    corrupt = tmp_path / "corrupt" / "intsac" / "Pendulum-v1_1" / "Pendulum-v1.zip"
    corrupt.parent.mkdir(parents=True)
    corrupt.write_bytes(b"PK\x03\x04 truncated")
    cases = ((tmp_path / "missing.zip", "does not exist"), (corrupt, "is not a model SB3 can load"))
    for missing_or_corrupt, expected in cases:
        result = train("intsac", "Pendulum-v1", tmp_path / "logs", "-i", str(missing_or_corrupt))
        assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-2000:]
        assert f"argument -i/--trained-agent: {missing_or_corrupt} {expected}" in result.stderr
    result = run_module(
        "sb3_intsac.enjoy",
        "--algo",
        "intsac",
        "--env",
        "Pendulum-v1",
        "-f",
        str(tmp_path / "corrupt"),
        "--no-render",
        cwd=tmp_path,
    )
    assert result.returncode == 2 and "Traceback" not in result.stderr, result.stderr[-2000:]
    assert f"the model {corrupt} is not a model SB3 can load" in result.stderr


@pytest.mark.parametrize("algo", ["intsac", "sac"])
def test_launcher_warns_when_the_budget_never_leaves_warm_up(tmp_path: Path, algo: str):
    result = train(
        algo,
        "Pendulum-v1",
        tmp_path / "logs",
        n_timesteps=100,
        params=["-params", "learning_starts:500", "policy_kwargs:dict(net_arch=[8])"],
    )
    assert_ok(result)
    assert "not past learning_starts=500: no gradient step will be taken" in result.stderr


def test_intsac_with_vecnormalize_is_evaluated_on_an_env_wrapped_like_its_training_env(tmp_path: Path):
    """A Discrete env with VecNormalize: EvalCallback copies the statistics (it crashed before) and does not warn."""
    result = train(
        "intsac",
        "CartPole-v1",
        tmp_path / "logs",
        "--eval-freq",
        "100",
        "--eval-episodes",
        "2",
        n_timesteps=300,
        params=[
            "-params",
            "learning_starts:100",
            "normalize:True",
            "train_freq:1",
            "gradient_steps:1",
            "policy_kwargs:dict(net_arch=[8])",
        ],
    )
    assert_ok(result)
    assert "not of the same type" not in result.stderr
    evaluations = np.load(run_dir(tmp_path / "logs", "intsac", "CartPole-v1") / "evaluations.npz")
    assert evaluations["timesteps"].tolist() == [100, 200, 300]


def test_the_launcher_trains_with_one_torch_thread_unless_asked(tmp_path: Path):
    args = [
        "--algo",
        "ppo",
        "--env",
        "CartPole-v1",
        "-n",
        "64",
        "-f",
        str(tmp_path / "logs"),
        "--eval-freq",
        "-1",
        *TINY["ppo"],
    ]
    assert_ok(run_module("sb3_intsac.train", *args, cwd=tmp_path))
    assert run_args(tmp_path / "logs", "num_threads") == 1
    assert_ok(run_module("sb3_intsac.train", *args, "--num-threads", "2", cwd=tmp_path))
    assert run_args(tmp_path / "logs", "num_threads", run_id=2) == 2


def run_args(log_folder: Path, key: str, run_id: int = 1):
    """A value of the run's args.yml (rl_zoo3 records the parsed command line there)."""
    with open(run_dir(log_folder, "ppo", "CartPole-v1", run_id) / "CartPole-v1" / "args.yml") as file:
        return dict(yaml.load(file, Loader=yaml.UnsafeLoader))[key]

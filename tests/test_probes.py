"""The research probes (``benchmarks.probes``) behind the docs' numbers, at tiny budgets: they run, and what they
write is what they measured."""

from __future__ import annotations

import csv
import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from conftest import (
    REPO,
    TIMEOUT,
    TINY,
    assert_ok,
    environment,
    run_compare,
)

from benchmarks.runner import statistics
from benchmarks.runner.results import read_result, result_path
from sb3_intsac import zoo

needs_dss = pytest.mark.skipif(
    importlib.util.find_spec("dss") is None, reason="the PowerGym envs need the powergym extra (dss-python)"
)


@needs_dss
def test_feeder_cost_times_each_feeder(tmp_path, data_dir, monkeypatch):
    from benchmarks.probes import feeder_cost

    monkeypatch.setenv("SB3_INTSAC_POWERGYM_DATA", str(data_dir))
    out = tmp_path / "cost.json"
    feeder_cost.main(
        [
            "--feeders",
            "13Bus",
            "34Bus",
            "--rounds",
            "1",
            "--gradient-steps",
            "2",
            "--env-steps",
            "3",
            "--batch-size",
            "8",
            "--out",
            str(out),
        ]
    )
    rows = {(row["feeder"], row["observation_kind"]): row for row in json.loads(out.read_text())["rows"]}
    assert list(rows) == [("13Bus", "nodes"), ("13Bus", "devices"), ("34Bus", "nodes"), ("34Bus", "devices")]
    assert [rows[key]["observation"] for key in rows] == [48, 21, 107, 34]
    assert rows["13Bus", "nodes"]["gradient_vs_first"] == 1.0 and rows["34Bus", "nodes"]["gradient_step_ms"] > 0
    one = rows["34Bus", "devices"]
    assert one["run_1e5_hours"] == pytest.approx(1e5 * (one["gradient_step_ms"] + one["env_step_ms"]) / 1e3 / 3600)
    assert "| 34Bus | nodes | 107 |" in out.with_suffix(".md").read_text()
    with pytest.raises(SystemExit):
        feeder_cost.main(["--rounds", "0"])


def test_oracle_search_table_has_one_row_per_controller():
    from benchmarks.probes import oracle_search

    rows = [
        dict(day=d, controller=c, seconds=1.0, **{"return": r})
        for d, c, r in ((1, "dss", -5.0), (3, "dss", -6.0), (1, "oracle", -4.0), (3, "oracle", -5.0))
    ]
    lines = oracle_search.table(rows).splitlines()
    assert lines[0] == "| controller | day 1 | day 3 | mean | seconds a day |"
    assert lines[2:] == ["| dss | -5.000 | -6.000 | -5.500 | 1.0 |", "| oracle | -4.000 | -5.000 | -4.500 | 1.0 |"]


def critic_probe(
    tmp_path: Path, data_dir: Path, env_id: str, algo: str, *compare_args: str
) -> tuple[dict, subprocess.CompletedProcess]:
    """A tiny ``benchmarks.compare`` run of ``algo`` (seed 0), then ``benchmarks.probes.critic_probe`` on it: its numbers."""
    out = tmp_path / "runs"
    assert_ok(
        run_compare(out, data_dir, "--envs", env_id, "--algos", algo, "--seeds", "1", "--workers", "1", *compare_args, *TINY)
    )
    numbers = tmp_path / "probe.json"
    command = [
        sys.executable,
        "-m",
        "benchmarks.probes.critic_probe",
        "--results",
        str(out),
        "--env",
        env_id,
        "--algo",
        algo,
        "--seed",
        "0",
        "--checkpoint-dir",
        str(tmp_path / "runs-checkpoints"),
        "--out",
        str(numbers),
    ]
    result = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True, timeout=TIMEOUT)
    assert_ok(result)
    return json.loads(numbers.read_text()), result


def test_critic_probe_compares_the_critic_with_the_true_returns(tmp_path, data_dir):
    data, result = critic_probe(tmp_path, data_dir, "PowerGym-13Bus-v0", "intsac", "--preset", "powergym")
    out = tmp_path / "runs"
    final = read_result(result_path(out, "PowerGym-13Bus-v0", "intsac", 0))["curve"][-1]["timesteps"]
    assert data["timesteps"] == final >= 200 and data["maximal_entropy"] == pytest.approx(2 * np.log(2) + 4 * np.log(33))
    assert 0 < data["policy_entropy"] <= data["maximal_entropy"] + 1e-4
    assert data["discounted_return"] < 0  # PowerGym's rewards are costs
    assert [row["n"] for row in data["dimensions"]] == [2, 2, 33, 33, 33, 33]
    for row in data["dimensions"]:
        assert row["values"][0] == 0 and row["values"][-1] == row["n"] - 1 and len(row["values"]) <= 17
        assert row["true_spread"] == pytest.approx(max(row["true_returns"]) - min(row["true_returns"]), abs=1e-2)
        assert row["true_best"] in row["values"] and row["critic_best"] in row["values"]
    # holding a dimension at the policy's own choice gives the policy's return
    first = data["dimensions"][0]
    assert first["true_returns"][first["values"].index(first["policy"])] == pytest.approx(data["policy_return"], abs=1e-3)
    assert "| dimension | n | policy | true best | critic best |" in result.stdout


def test_critic_probe_discounts_up_to_a_terminal_state_and_through_a_time_limit():
    from benchmarks.probes.critic_probe import discounted_returns

    rewards = np.array([1.0, 2.0, 4.0, 8.0])
    assert discounted_returns(rewards, 0.5) == pytest.approx([1 + 1 + 1 + 1, 2 + 2 + 2, 4 + 4, 8])
    # step 1 ends its episode in a terminal state: steps 0 and 1 do not see what comes after
    assert discounted_returns(rewards, 0.5, np.array([0, 1, 0, 0])) == pytest.approx([2, 2, 8, 8])


def test_critic_probe_of_a_run_that_is_not_powergym(tmp_path, data_dir):
    data, result = critic_probe(tmp_path, data_dir, "Pendulum-v1", "intsac-d9")
    assert data["maximal_entropy"] == pytest.approx(np.log(9)) and len(data["policy_entropy_per_dimension"]) == 1
    assert data["policy_entropy_per_dimension"][0] == pytest.approx(data["policy_entropy"])
    assert 0 < data["policy_entropy"] <= np.log(9) + 1e-4
    assert data["discounted_return"] < 0  # Pendulum's rewards are costs
    assert "dimensions" not in data and "| dimension | n | policy |" not in result.stdout  # the day probe is PowerGym's
    (row,) = data["integer_sweep"]
    assert row["n"] == 9 and row["spread"] >= row["gain"] >= 0 and 0 <= row["policy_is_best"] <= 1
    assert "| dimension | n | Q spread |" in result.stdout
    # the run's one 200-step episode, as it was played, ended at Pendulum's time limit
    (row,) = data["training_episodes"]
    assert row["steps"] == [0, 10_000] and row["episodes"] == 1 and row["mean_length"] == 200
    assert row["time_limits"] == 1 and row["mean_return"] == row["best_return"] < 0
    assert "| env steps | episodes ended |" in result.stdout
    # a run that acts on a grid already has nothing to snap: benchmarks.probes.quantized_policy refuses it by name
    command = [
        sys.executable,
        "-m",
        "benchmarks.probes.quantized_policy",
        "--results",
        str(tmp_path / "runs"),
        "--env",
        "Pendulum-v1",
        "--algo",
        "intsac-d9",
        "--seed",
        "0",
        "--checkpoint-dir",
        str(tmp_path / "runs-checkpoints"),
    ]
    refused = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True, timeout=TIMEOUT)
    assert refused.returncode == 2 and "intsac-d9 acts on an integer grid already" in refused.stderr


def test_critic_probe_sweeps_each_dimensions_integers_against_the_slope():
    import torch as th

    from benchmarks.runner.critic import integer_sweep

    # Q = -(x_0 - 0.5)^2 - x_1 on the grids of n = 5 (-1, -0.5, 0, 0.5, 1) and n = 3 (-1, 0, 1): best integers 3 and 0
    def q(observations, actions):
        return -((actions[:, 0] - 0.5) ** 2) - actions[:, 1] + 0 * observations[:, 0]

    policy = np.array([[0, 0], [3, 2], [4, 1]])
    rows = integer_sweep(q, th.zeros(3, 1), policy, np.array([5, 3]))
    first, second = rows
    assert first["n"] == 5 and first["spread"] == pytest.approx(2.25)  # Q from -2.25 (x = -1) to 0 (x = 0.5)
    assert first["gain"] == pytest.approx((2.25 + 0 + 0.25) / 3) and first["policy_is_best"] == pytest.approx(1 / 3)
    assert first["best_at_an_end"] == 0 and first["policy_at_an_end"] == pytest.approx(2 / 3)
    # dQ/dx_0 = -2 (x_0 - 0.5): +3 at x = -1 (toward the best, up), -1 at x = 1 (toward it, down)
    assert first["slope_toward_best"] == 1
    # dQ/dx_1 = -1 everywhere: toward the best (0) from 2 and from 1; the policy's 0 is the best already
    assert second["spread"] == pytest.approx(2) and second["best_at_an_end"] == 1 and second["slope_toward_best"] == 1
    # a slope that points away: Q = x^2 + 0.1 x is best at x = 1 (integer 4), but falls toward x = -1 from x = -0.5
    away = integer_sweep(lambda o, a: a[:, 0] ** 2 + 0.1 * a[:, 0], th.zeros(1, 1), np.array([[1]]), np.array([5]))
    assert away[0]["policy_is_best"] == 0 and away[0]["best_at_an_end"] == 1 and away[0]["slope_toward_best"] == 0
    # where the policy's integer is the best on every state, there is no direction to judge
    assert integer_sweep(q, th.zeros(1, 1), np.array([[3, 0]]), np.array([5, 3]))[0]["slope_toward_best"] is None


def test_snap_to_grid_takes_the_nearest_point_of_the_bounds_grid():
    from benchmarks.probes.quantized_policy import snap_to_grid

    low, high = np.array([-1.0, 0.0]), np.array([1.0, 4.0])  # 5 points: -1, -0.5, 0, 0.5, 1 and 0, 1, 2, 3, 4
    actions = np.array([[0.3, 2.9], [-2.0, 5.0], [1.0, 0.4]], dtype=np.float32)
    snapped = snap_to_grid(actions, low, high, 5)
    assert snapped.dtype == np.float32 and snapped.tolist() == [[0.5, 3.0], [-1.0, 4.0], [1.0, 0.0]]
    with pytest.raises(ValueError, match="n >= 2"):
        snap_to_grid(actions, low, high, 1)
    with pytest.raises(ValueError, match="infinite bounds"):
        snap_to_grid(actions, low, np.array([1.0, np.inf]), 5)


def test_quantized_policy_replays_a_continuous_run_on_its_grids(tmp_path, data_dir):
    out = tmp_path / "runs"
    assert_ok(run_compare(out, data_dir, "--envs", "Pendulum-v1", "--algos", "sac", "--seeds", "1", "--workers", "1", *TINY))
    numbers = tmp_path / "quantized.json"
    chosen = [
        "--results",
        str(out),
        "--env",
        "Pendulum-v1",
        "--seed",
        "0",
        "--checkpoint-dir",
        str(tmp_path / "runs-checkpoints"),
    ]
    command = [
        sys.executable,
        "-m",
        "benchmarks.probes.quantized_policy",
        *chosen,
        "--n-bins",
        "2",
        "100001",
        "--episodes",
        "3",
        "--out",
        str(numbers),
    ]
    result = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True, timeout=TIMEOUT)
    assert_ok(result)
    data = json.loads(numbers.read_text())
    continuous, two, fine = data["settings"]
    assert [row["n_bins"] for row in data["settings"]] == [None, 2, 100001] and data["algo"] == "sac"
    for row in data["settings"]:
        assert [episode["length"] for episode in row["episodes"]] == [200] * 3 and row["time_limits"] == 1
        assert row["mean_return"] == pytest.approx(np.mean([episode["return"] for episode in row["episodes"]]))
    assert continuous["mean_distance"] == continuous["largest_distance"] == 0
    assert 0 <= two["mean_distance"] <= two["largest_distance"] <= 0.5 + 1e-6
    assert fine["largest_distance"] <= 0.51  # float32 actions, on a step of 4e-5
    # the same reset seeds for every setting: a grid too fine to matter plays the continuous policy's episodes
    for played, replayed in zip(continuous["episodes"], fine["episodes"]):
        assert replayed["return"] == pytest.approx(played["return"], abs=0.5)
    assert "| snapped to 2 points |" in result.stdout
    # the critic probe reads an integer policy's grid: it refuses a continuous run by name
    probe = subprocess.run(
        [sys.executable, "-m", "benchmarks.probes.critic_probe", *chosen, "--algo", "sac"],
        cwd=REPO,
        env=environment(data_dir),
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert probe.returncode == 2 and "sac is a continuous learner" in probe.stderr


def test_critic_probe_groups_the_buffers_episodes_by_where_they_ended():
    from benchmarks.probes.critic_probe import training_episodes

    # episodes of steps 0-1 (a fall), 2-4 (a time limit) and 5-6 (a fall); the buffer begins at env step 8
    rewards = np.array([1.0, 1.0, 2.0, 2.0, 2.0, 5.0, 5.0, 9.0])
    dones = np.array([0, 1, 0, 0, 1, 0, 1, 0])
    timeouts = np.array([0, 0, 0, 0, 1, 0, 0, 0])
    rows = training_episodes(rewards, dones, timeouts, first_step=8, window=5)
    assert [row["steps"] for row in rows] == [[5, 10], [10, 15]]
    assert rows[0] == dict(steps=[5, 10], episodes=1, mean_return=2.0, best_return=2.0, mean_length=2.0, time_limits=0.0)
    assert rows[1]["episodes"] == 2 and rows[1]["mean_return"] == 8.0 and rows[1]["best_return"] == 10.0
    assert rows[1]["mean_length"] == 2.5 and rows[1]["time_limits"] == 0.5
    with pytest.raises(ValueError, match="window"):
        training_episodes(rewards, dones, timeouts, first_step=0, window=0)


@pytest.mark.parametrize(
    "env_kwargs, hyperparams, extra, masked",
    [
        ({}, {}, 0, False),
        ({}, {"env_wrapper": "sb3_intsac.wrappers.FiniteHorizon"}, 1, False),  # the hour of a finite-horizon entry
        ({"max_tap_change": 2}, {}, 0, True),  # masks even where the config.yml does not list their wrapper
    ],
)
def test_the_figures_run_a_day_in_the_runs_own_env(powergym_data_env, env_kwargs, hyperparams, extra, masked):
    from benchmarks.runner.trained import evaluation_env
    from sb3_intsac.masks import is_masked_space

    zoo.import_env_packages()
    result = {
        "run": {"env": "PowerGym-13Bus-v0", "eval_env_kwargs": {"load_profiles": "test", **env_kwargs}},
        "hyperparams": hyperparams,
    }
    env, plain = evaluation_env(result), evaluation_env({"run": result["run"]}, max_tap_change=None)
    assert is_masked_space(env.observation_space) == masked
    if not masked:
        assert env.observation_space.shape[0] == plain.observation_space.shape[0] + extra
        assert env.reset(options={"load_profile": 1})[0].shape == env.observation_space.shape
    assert evaluation_env(result, dss_control=True).unwrapped.dss_control  # the controllers' day, the same env


def test_policy_day_figure_of_a_trained_powergym_run(tmp_path, data_dir):
    # A run with the tap-rate limit: its model was trained with masks, and the day is run in the same settings
    out = tmp_path / "pg"
    assert_ok(
        run_compare(
            out,
            data_dir,
            "--preset",
            "powergym",
            "--envs",
            "PowerGym-13Bus-v0",
            "--algos",
            "intsac",
            "--seeds",
            "1",
            "--workers",
            "1",
            "--env-kwargs",
            "max_tap_change=2",
            *TINY,
        )
    )
    figure = tmp_path / "day.png"
    command = [
        sys.executable,
        "-m",
        "benchmarks.probes.policy_day",
        "--results",
        str(out),
        "--env",
        "PowerGym-13Bus-v0",
        "--checkpoint-dir",
        str(tmp_path / "pg-checkpoints"),
        "--out",
        str(figure),
    ]
    result = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True, timeout=TIMEOUT)
    assert_ok(result)
    printed = json.loads(result.stdout.strip().splitlines()[-1])
    assert printed["day"] == 1 and printed["seed"] == 0  # the first test day (odd indices)
    assert figure.stat().st_size > 10_000
    with open(figure.with_suffix(".csv")) as file:
        rows = list(csv.DictReader(file))
    assert [(row["controller"], int(row["hour"])) for row in rows] == [
        (name, hour) for name in ("policy", "opendss") for hour in range(1, 25)
    ]
    taps = [int(row[key]) for row in rows for key in row if key.startswith("tap ")]
    assert len(taps) == 48 * 3 and all(0 <= tap <= 32 for tap in taps)
    policy_taps = np.array([[int(row[key]) for key in row if key.startswith("tap ")] for row in rows[:24]])
    assert np.abs(np.diff(np.vstack([np.full(3, 32), policy_taps]), axis=0)).max() <= 2  # the limit held
    assert all(float(row["v min"]) <= float(row["v max"]) for row in rows)
    # OpenDSS's controllers leave the battery idle; their return is that of the dss baseline on this day
    assert all(float(row["battery kW Battery.batt1"]) == 0 for row in rows if row["controller"] == "opendss")
    assert -7 < printed["opendss_return"] < -4

    # The policy's sampled actions instead of its argmax: the same day, another figure
    sampled = tmp_path / "sampled.png"
    result = subprocess.run(
        [*command[:-1], str(sampled), "--stochastic"],
        cwd=REPO,
        env=environment(data_dir),
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert_ok(result)
    assert json.loads(result.stdout.strip().splitlines()[-1])["stochastic"] and sampled.stat().st_size > 10_000

    # A run without checkpoints cannot be shown, and the message says why
    command[command.index("--checkpoint-dir") + 1] = str(tmp_path / "elsewhere")
    result = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True, timeout=TIMEOUT)
    assert result.returncode == 2 and "no final checkpoint" in result.stderr


def test_settings_sweep_reaches_the_model_and_counts_fallbacks(tmp_path):
    from benchmarks.probes import entropy_sweep

    result = entropy_sweep.run_one("gumbel 0.5", 5, 0, timesteps=200, eval_freq=100, eval_episodes=1, net_arch=[8])
    assert result["gumbel_temperature"] == 0.5 and result["learning_rate"] == 1e-3
    assert [point["timesteps"] for point in result["curve"]] == [100, 200]
    assert all("mean_stochastic" in point for point in result["curve"])
    for seed, final in enumerate([-150.0, -700.0, -900.0]):  # two of three end below the fallback line
        curve = [dict(timesteps=200, mean=final, std=0.0, mean_stochastic=final - 10, wall=1.0)]
        entropy_sweep.write_atomic(tmp_path / f"gumbel_0.5_d5_s{seed}.json", {**result, "seed": seed, "curve": curve})
    row = next(line for line in entropy_sweep.table(tmp_path).splitlines() if line.startswith("| gumbel 0.5 |"))
    # the deterministic final -583 +- 317 over the three seeds, the stochastic one 10 lower, 2 of 3 fell back
    assert row.startswith("| gumbel 0.5 | 3 | -583 +- 317 | -593 +- 317 | 2/3 |") and row.endswith("| - |")
    for seed, final in enumerate([-200.0, -400.0]):  # continuous SAC: the integer settings are compared with it
        curve = [dict(timesteps=200, mean=final, std=0.0, mean_stochastic=final, wall=1.0)]
        entropy_sweep.write_atomic(
            tmp_path / f"sac_s{seed}.json", {**result, "setting": "sac", "n_bins": None, "seed": seed, "curve": curve}
        )
    row = next(line for line in entropy_sweep.table(tmp_path).splitlines() if line.startswith("| gumbel 0.5 |"))
    difference, low, high = statistics.bootstrap_ci(
        np.array([-150.0, -700.0, -900.0]), np.array([-200.0, -400.0]), "difference"
    )
    assert round(difference) == -283 and row.endswith(f"| {difference:+.0f} [{low:+.0f}, {high:+.0f}] |")


def test_threads_table_gives_the_ratio_per_condition():
    from benchmarks.probes import threads

    rows = [
        dict(condition="alone", threads="1 thread", seconds=100.0),
        dict(condition="alone", threads="default", seconds=150.0),
        dict(condition="beside a busy process", threads="1 thread", seconds=120.0),
        dict(condition="beside a busy process", threads="default", seconds=600.0),
    ]
    lines = threads.table(rows).splitlines()
    assert lines[2] == "| alone | 100 s | 150 s | 1.50 |"
    assert lines[3] == "| beside a busy process | 120 s | 600 s | 5.00 |"
    assert threads.THREADS["1 thread"] == ["--num-threads", "1"]  # rl_zoo3's flag; -1 is torch's default


def test_throughput_times_each_integer_algorithm_against_its_parent(tmp_path, monkeypatch):
    """One round at a tiny budget: every model of the family's table is timed, each against its own parent."""
    from benchmarks.probes import throughput

    out = tmp_path / "throughput.json"
    monkeypatch.setattr(sys, "argv", ["throughput", "--env", "Pendulum-v1", "--rounds", "1", "--steps", "20",
                                      "--gradient-steps", "2", "--batch-size", "16", "--family", "sac", "crossq",
                                      "--n-bins", "3", "--out", str(out)])  # fmt: skip
    throughput.main()
    rows = {row["model"]: row for row in json.loads(out.read_text())["rows"]}
    assert set(rows) == {"continuous SAC", "integer SAC d3", "continuous CrossQ", "integer CrossQ d3"}
    assert rows["integer CrossQ d3"]["parent"] == "continuous CrossQ" and rows["integer SAC d3"]["parent"] == "continuous SAC"
    assert rows["continuous SAC"]["time_ratio_per_gradient_step"] == 1.0
    assert rows["integer SAC d3"]["gradient_steps_per_s"] > 0 and rows["integer SAC d3"]["time_ratio_per_env_step"] > 0
    assert "| integer CrossQ d3 | continuous CrossQ |" in out.with_suffix(".md").read_text()


def test_exploration_probe_trains_the_run_again_and_traces_it(tmp_path, data_dir):
    out = tmp_path / "runs"
    assert_ok(
        run_compare(out, data_dir, "--envs", "CartPole-v1", "--algos", "intsac-cat", "--seeds", "1", "--workers", "1", *TINY)
    )
    probe = tmp_path / "probe"
    command = [
        sys.executable,
        "-m",
        "benchmarks.probes.exploration",
        "--results",
        str(out),
        "--env",
        "CartPole-v1",
        "--algo",
        "intsac-cat",
        "--seeds",
        "0",
        "--timesteps",
        "200",
        "--every",
        "100",
        "--out",
        str(probe),
    ]
    result = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True, timeout=TIMEOUT)
    assert_ok(result)
    data = json.loads((probe / "CartPole-v1-intsac-cat-seed_0.json").read_text())
    # the same run again: its evaluations at 100 and 200 steps are the result file's (whose run went on to 256, the
    # end of its first rollout of 256 steps)
    recorded = read_result(result_path(out, "CartPole-v1", "intsac-cat", 0))["curve"]
    assert [p["timesteps"] for p in recorded] == [100, 200, 256]
    assert data["reproduced"] and [r["evaluation"] for r in data["rows"]] == [p["mean"] for p in recorded[:2]]
    assert [r["timesteps"] for r in data["rows"]] == [100, 200]
    for row in data["rows"]:
        assert 0 <= row["policy_entropy"] <= np.log(2) + 1e-5 and 0.5 <= row["top_probability"] <= 1
        assert len(row["q_spread"]) == 1 and row["q_spread"][0] >= 0
        assert len(row["step_toward_best"]) == 1 and 0 <= row["step_toward_best"][0] <= 1
        # CartPole's episodes end by falling (a terminal state) long before its time limit of 500 steps
        assert row["episodes"] > 0 and row["reached"] == row["episodes"]
    assert data["rows"][-1]["reached_total"] == sum(r["reached"] for r in data["rows"])
    assert "| 200 |" in (probe / "table.md").read_text()
    assert data["status"] == "done" and data["params"] == {}
    # a second call finds the run traced and skips it
    again = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True, timeout=TIMEOUT)
    assert_ok(again)
    assert "is done: skipped" in again.stdout
    # a variant of the run (--params, named by --label) is traced beside it, not compared with the result file
    variant = [*command, "--params", "learning_starts=0", "--label", "start0"]
    assert_ok(subprocess.run(variant, cwd=REPO, env=environment(data_dir), capture_output=True, text=True, timeout=TIMEOUT))
    data = json.loads((probe / "CartPole-v1-intsac-cat-start0-seed_0.json").read_text())
    assert data["params"] == {"learning_starts": 0} and data["reproduced"] is None and data["status"] == "done"
    assert "CartPole-v1 intsac-cat seed 0, learning_starts=0" in (probe / "table.md").read_text()
    refused = subprocess.run([*command, "--params", "learning_starts=0"], cwd=REPO, capture_output=True, text=True)
    assert refused.returncode == 2 and "--params and --label go together" in refused.stderr

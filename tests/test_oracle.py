"""The PowerGym upper reference (``sb3_intsac.envs.powergym.oracle``): snapshot and restore, the search, its limits."""

from __future__ import annotations

import numpy as np
import pytest

pytest.importorskip("dss", reason="the PowerGym envs need the powergym extra (dss-python)")

from sb3_intsac.envs.powergym import PowerGymEnv  # noqa: E402
from sb3_intsac.envs.powergym.oracle import GreedyOracle, SearchTooSlow  # noqa: E402
from sb3_intsac.spaces import mask_bounds  # noqa: E402

DAY = 1  # a 13Bus test day


def _day_return(env: PowerGymEnv, act) -> float:
    env.reset(options=dict(load_profile=DAY))
    total, done = 0.0, False
    while not done:
        _, reward, terminated, truncated, _ = env.step(act())
        total, done = total + reward, terminated or truncated
    return total


def test_restore_gives_the_step_again(data_dir):
    env = PowerGymEnv("13Bus", data_dir=data_dir, load_profiles="test")
    env.reset(options=dict(load_profile=DAY))
    rng = np.random.default_rng(0)
    for _ in range(3):
        env.step(rng.integers(env.nvec))
    snapshot = env.snapshot()
    first, second = rng.integers(env.nvec), rng.integers(env.nvec)
    obs, reward, _, _, info = env.step(first)
    env.step(second)
    env.restore(snapshot)
    assert env.t == 3
    again, reward_again, _, _, info_again = env.step(first)
    # the power flow starts from the last solution, which moves a converged one by less than OpenDSS's tolerance
    # (1e-4 pu; measured here: 2e-6)
    np.testing.assert_allclose(again, obs, atol=1e-4)
    assert reward_again == pytest.approx(reward, abs=1e-4)
    assert info_again["ctrl_reward"] == pytest.approx(info["ctrl_reward"], abs=1e-12)

    env.reset(options=dict(load_profile=3))
    with pytest.raises(ValueError, match="load profile 1"):
        env.restore(snapshot)
    dss = PowerGymEnv("13Bus", data_dir=data_dir, dss_control=True)
    dss.reset()
    with pytest.raises(RuntimeError, match="dss_control"):
        dss.snapshot()


def test_the_oracle_beats_opendss_controllers_on_a_recorded_day(data_dir):
    env = PowerGymEnv("13Bus", data_dir=data_dir, load_profiles="test")
    oracle = GreedyOracle(env, lookahead=3)
    oracle_return = _day_return(env, oracle.act)
    dss = PowerGymEnv("13Bus", data_dir=data_dir, load_profiles="test", dss_control=True)
    dss_return = _day_return(dss, lambda: None)
    rng = np.random.default_rng(0)
    random_return = _day_return(env, lambda: rng.integers(env.nvec))
    # measured: about -4.9 against OpenDSS's -5.22 and random's -44 on this day
    assert oracle_return > dss_return > random_return
    assert oracle.steps_tried > 24 * oracle.tries_per_sweep  # it searched every hour
    # the count behind the time estimate (estimate_seconds) is that of a day's search, to within a factor of 2
    assert 0.5 < oracle.steps_tried / oracle.power_flows_per_day() < 2


def test_the_oracle_keeps_to_the_tap_rate_limit_and_masks(data_dir):
    env = PowerGymEnv("13Bus", data_dir=data_dir, load_profiles="test", max_tap_change=2)
    oracle = GreedyOracle(env, lookahead=2)
    env.reset(options=dict(load_profile=DAY))
    n_cap, n_reg = env.n_cap, env.n_reg
    moved = 0
    for _ in range(4):
        mask, taps = env.action_masks(), env.reg_tap_number.copy()
        action = oracle.act()
        np.testing.assert_array_equal(env.reg_tap_number, taps)  # the search left the env as it was
        offsets = mask_bounds(env.nvec)[:-1]
        assert mask[offsets + action].all(), "the oracle chose an integer its mask forbids"
        assert np.abs(action[n_cap : n_cap + n_reg] - taps).max() <= 2
        moved += int(np.abs(action[n_cap : n_cap + n_reg] - taps).sum())
        env.step(action)
    assert moved > 0  # from tap 32, where the day starts, the voltages call for lower taps


def test_the_oracle_commands_relative_moves(data_dir):
    env = PowerGymEnv("13Bus", data_dir=data_dir, load_profiles="test", tap_moves=2)
    oracle = GreedyOracle(env, lookahead=2)
    env.reset(options=dict(load_profile=DAY))
    n_cap, n_reg = env.n_cap, env.n_reg
    for _ in range(3):
        mask, action = env.action_masks(), oracle.act()
        offsets = mask_bounds(env.nvec)[:-1]
        assert mask[offsets + action].all() and (action[n_cap : n_cap + n_reg] <= 4).all()
        env.step(action)
    assert (env.reg_tap_number < 32).any()  # it lowered the taps from 32, a move of at most 2 an hour
    assert (env.reg_tap_number >= 32 - 2 * 3).all()


def test_the_oracle_refuses_what_it_cannot_search(data_dir):
    with pytest.raises(ValueError, match="continuous_battery"):
        GreedyOracle(PowerGymEnv("13Bus", data_dir=data_dir, continuous_battery=True))
    with pytest.raises(ValueError, match="dss_control"):
        GreedyOracle(PowerGymEnv("13Bus", data_dir=data_dir, dss_control=True))
    with pytest.raises(ValueError, match="PowerGymEnv"):
        GreedyOracle("13Bus")  # type: ignore[arg-type]
    env = PowerGymEnv("13Bus", data_dir=data_dir)
    with pytest.raises(ValueError, match="lookahead"):
        GreedyOracle(env, lookahead=0)
    env.reset()
    oracle = GreedyOracle(env)
    estimate = oracle.estimate_seconds(episodes=10)
    assert estimate > 0 and env.t == 0
    with pytest.raises(SearchTooSlow, match=r"13Bus would take about .* for 10 days"):
        oracle.estimate_seconds(episodes=10, limit_s=estimate / 100)


def test_the_runner_scores_the_oracle_beside_the_other_baselines(tmp_path, data_dir):
    import json
    import os
    import subprocess
    import sys
    from pathlib import Path

    repo = Path(__file__).resolve().parent.parent
    out = tmp_path / "out"
    command = [
        sys.executable,
        "-m",
        "benchmarks.compare",
        "--preset",
        "quick",
        "--envs",
        "PowerGym-13Bus-v0",
        "--algos",
        "oracle",
        "dss",
        "--seeds",
        "1",
        "--eval-episodes",
        "1",
        "--workers",
        "1",
        "--out",
        str(out),
        "--checkpoint-dir",
        str(tmp_path / "checkpoints"),
    ]
    result = subprocess.run(
        command,
        cwd=repo,
        capture_output=True,
        text=True,
        timeout=600,
        env={**os.environ, "SB3_INTSAC_POWERGYM_DATA": str(data_dir)},
    )
    assert result.returncode == 0, result.stdout[-3000:] + result.stderr[-3000:]
    assert "oracle seed 0: searching 1 days, about" in result.stdout
    scores = {
        algo: json.loads((out / "PowerGym-13Bus-v0" / algo / "seed_0.json").read_text())["curve"][0]
        for algo in ("oracle", "dss")
    }
    assert scores["oracle"]["mean"] > scores["dss"]["mean"]  # the same day (the same seed draws it)
    assert "ctrl_reward" in scores["oracle"]["terms"]


def test_the_docs_example_runs(data_dir, monkeypatch):
    from pathlib import Path

    monkeypatch.setenv("SB3_INTSAC_POWERGYM_DATA", str(data_dir))
    text = (Path(__file__).resolve().parent.parent / "docs" / "powergym.md").read_text()
    code = text.split("## Upper reference", 1)[1].split("```python\n", 1)[1].split("```", 1)[0]
    namespace: dict = {}
    exec(compile(code, "docs/powergym.md", "exec"), namespace)
    assert len(namespace["returns"]) == 2 and max(namespace["returns"]) > -10  # random is about -45 a day

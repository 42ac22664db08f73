"""The report (``benchmarks.report``) and its statistics (``benchmarks.runner.statistics``) on result files written
here: the comparisons, the normalized score, the time to a good policy, where the cost goes, several folders as one."""

import shutil
import subprocess
import sys

import numpy as np
import pytest
from conftest import REPO, curve_result, fake_result

from benchmarks import report
from benchmarks.runner import statistics, tables
from benchmarks.runner.results import FORMAT, InvalidResult, read_result, result_path, write_atomic


def test_gumbel_rao_rows_compare_with_their_stgs_twin(tmp_path):
    finals = {"sac": [5.0, 7.0], "intsac-d17-gr8": [4.0, 6.0], "intsac-d17": [1.0, 3.0], "random": [0.0, 0.0]}
    for algo, values in finals.items():
        for seed, final in enumerate(values):
            fake_result(tmp_path, "Pendulum-v1", algo, seed, final)
    for seed, final in enumerate([-3.0, -1.0]):
        fake_result(tmp_path, "PowerGym-13Bus-v0", "intsac-gr8", seed, final)
        fake_result(tmp_path, "PowerGym-13Bus-v0", "intsac", seed, final - 4.0)
    rows = report.parse_table(report.write_report(tmp_path))
    # a Gumbel-Rao row follows its twin, and is compared with it; the twin is still compared with SAC
    assert [(row["algorithm"], row["vs"]) for row in rows] == [
        ("sac", ""),
        ("intsac-d17", "sac"),
        ("intsac-d17-gr8", "intsac-d17"),
        ("random", ""),
        ("intsac", ""),
        ("intsac-gr8", "intsac"),
    ]
    by_name = {row["algorithm"]: row["ratio or difference [95% CI]"] for row in rows}
    assert by_name["intsac-d17-gr8"].startswith("ratio 2.500") and by_name["intsac-d17"].startswith("ratio 0.333")
    assert by_name["intsac-gr8"].startswith("difference +4")  # a negative baseline: the difference
    assert tables.label("intsac-d17-gr8") == "integer SAC d17, Gumbel-Rao R=8"
    assert tables.style("intsac-gr8") == (tables.STYLE["intsac"][0], "-.")


def test_the_curve_band_is_a_95_percent_interval_of_the_mean():
    from scipy import stats

    group = [{"curve": [dict(timesteps=10, mean=value)]} for value in (1.0, 2.0, 6.0)]
    steps, mean, half_width = statistics.mean_curve(group)
    assert steps.tolist() == [10] and mean[0] == pytest.approx(3.0)
    interval = stats.t.interval(0.95, 2, loc=3.0, scale=stats.sem([1.0, 2.0, 6.0]))
    assert half_width[0] == pytest.approx(interval[1] - 3.0)
    assert statistics.mean_curve(group[:1])[2].tolist() == [0.0]  # one seed: no interval


def test_critic_input_rows_compare_categorical_with_ordinal(tmp_path):
    finals = {
        "intsac-cat": [4.0, 6.0],
        "intsac-ord": [1.0, 3.0],
        "ppo": [2.0, 2.0],
        "dqn": [3.0, 5.0],
        "intsac-gr8-cat": [6.0, 6.0],
        "intsac-catx": [7.0, 7.0],
    }
    for algo, values in finals.items():
        for seed, final in enumerate(values):
            fake_result(tmp_path, "CartPole-v1", algo, seed, final)
    rows = {row["algorithm"]: row for row in report.parse_table(report.write_report(tmp_path))}
    # the categorical variant against its ordinal twin, the ordinal one against PPO, a Gumbel-Rao one its STGS twin
    assert {algo: row["vs"] for algo, row in rows.items()} == {
        "intsac-cat": "intsac-ord",
        "intsac-ord": "ppo",
        "intsac-gr8-cat": "intsac-cat",
        "intsac-catx": "intsac-cat",
        "ppo": "",
        "dqn": "",
    }
    assert rows["intsac-cat"]["ratio or difference [95% CI]"].startswith("ratio 2.500")
    assert rows["intsac-ord"]["ratio or difference [95% CI]"].startswith("ratio 1.000")  # both positive
    assert tables.label("intsac-cat") == "integer SAC, categorical"
    assert tables.label("intsac-d9-ord") == "integer SAC d9, ordinal" and tables.label("dqn") == "DQN"
    assert tables.label("intsac-catx") == "integer SAC, categorical, expectation step"


def test_several_folders_are_reported_as_one_and_a_run_in_two_is_refused(tmp_path):
    stgs, rao, dest = tmp_path / "stgs", tmp_path / "rao", tmp_path / "both"
    for seed, final in enumerate([1.0, 3.0]):
        fake_result(stgs, "Pendulum-v1", "intsac-d17", seed, final)
        fake_result(rao, "Pendulum-v1", "intsac-d17-gr8", seed, final + 3.0)
    rows = report.parse_table(report.write_report([stgs, rao], dest))
    # the variant written into its own folder is compared with its twin of the other folder
    assert [(row["algorithm"], row["vs"], row["seeds"]) for row in rows] == [
        ("intsac-d17", "", "2"),
        ("intsac-d17-gr8", "intsac-d17", "2"),
    ]
    assert rows[1]["ratio or difference [95% CI]"].startswith("ratio 2.500")
    assert (dest / "table.md").exists() and not (stgs / "table.md").exists() and not (rao / "table.md").exists()
    with pytest.raises(ValueError, match="need a destination"):
        report.write_report([stgs, rao])
    fake_result(rao, "Pendulum-v1", "intsac-d17", 1, 9.0)  # seed 1 of the twin in both folders: which one?
    with pytest.raises(ValueError, match=r"stgs/Pendulum-v1/intsac-d17/seed_1.json and .*rao/Pendulum-v1/intsac-d17/seed_1"):
        report.write_report([stgs, rao], dest)
    result = subprocess.run(
        [sys.executable, "-m", "benchmarks.report", str(stgs), str(rao), "--dest", str(dest)],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert result.returncode == 2 and "are the same run (Pendulum-v1 intsac-d17 seed 1)" in result.stderr


def test_normalized_score_runs_from_random_to_the_oracle(tmp_path):
    env = "PowerGym-13Bus-v0"
    for seed, (low, high, learned) in enumerate([(-40.0, -4.0, -6.0), (-44.0, -5.0, -8.0), (-42.0, -4.5, -7.0)]):
        curve_result(tmp_path, env, "random", seed, [low])
        curve_result(tmp_path, env, "oracle", seed, [high])
        curve_result(tmp_path, env, "intsac", seed, [-20.0, learned])
        curve_result(tmp_path, env, "dss", seed, [-5.2])
    text = report.write_report(tmp_path)
    rows = {row["algorithm"]: row for row in report.parse_table(text, report.NORMALIZED_COLUMNS)}
    assert set(rows) == {"intsac", "dss"}  # random and the oracle are the scale's ends
    estimate, low, high = (
        float(x)
        for x in rows["intsac"]["normalized score [95% CI]"].replace("[", "").replace("]", "").replace(",", "").split()
    )
    assert estimate == pytest.approx((-7.0 + 42.0) / (-4.5 + 42.0), abs=1e-3)
    assert low < estimate < high < 1.0
    assert float(rows["dss"]["normalized score [95% CI]"].split()[0]) == pytest.approx((-5.2 + 42) / (-4.5 + 42), abs=1e-3)
    assert (tmp_path / "powergym-vs-dss.png").stat().st_size > 0  # the costs relative to dss's, beside the returns
    # without oracle results there is no normalized table; without dss, no relative figure
    shutil.rmtree(tmp_path / env / "oracle")
    assert "normalized score" not in report.write_report(tmp_path)
    shutil.rmtree(tmp_path / env / "dss")
    (tmp_path / "powergym-vs-dss.png").unlink()
    report.write_report(tmp_path)
    assert (tmp_path / "powergym.png").exists() and not (tmp_path / "powergym-vs-dss.png").exists()


def test_time_to_a_good_policy(tmp_path):
    env = "PowerGym-13Bus-v0"
    for seed in range(3):
        curve_result(tmp_path, env, "random", seed, [-40.0])
        curve_result(tmp_path, env, "dss", seed, [-10.0])
    # halfway is -25: intsac's seeds reach it at 200, 300, 300 steps; dss (-10) only seed 0, at 400
    for seed, means in enumerate([[-30, -20, -15, -9], [-35, -30, -24, -11], [-38, -26, -25, -12]]):
        curve_result(tmp_path, env, "intsac", seed, means)
    for seed, means in enumerate([[-30, -20], [-50, -50], [-50, -50]]):  # PPO: one seed of three gets halfway
        curve_result(tmp_path, env, "ppo", seed, means)
    text = report.write_report(tmp_path)
    rows = {(row["algorithm"], row["target"]): row for row in report.parse_table(text, report.TIME_COLUMNS)}
    assert rows["intsac", "halfway random to dss"]["target return"] == "-25"
    assert rows["intsac", "halfway random to dss"]["seeds that reach it"] == "3/3"
    assert rows["intsac", "halfway random to dss"]["median env steps"] == "300"
    assert rows["intsac", "halfway random to dss"]["median wall-clock"] == "3.0 min"
    assert rows["intsac", "dss"]["seeds that reach it"] == "1/3"
    assert rows["intsac", "dss"]["median env steps"] == "not reached"
    assert rows["ppo", "halfway random to dss"]["median env steps"] == "not reached"
    assert len(rows) == 4 and len(report.parse_table(text)) == 4  # the results table is read apart
    # The area under the curve: intsac seed 0 evaluated -30, -20, -15, -9 at steps 100..400
    areas = {row["algorithm"]: row for row in report.parse_table(text, report.AUC_COLUMNS)}
    assert set(areas) == {"intsac", "ppo"}
    expected = np.mean(
        [np.trapezoid(m, dx=100) / 300 for m in ([-30, -20, -15, -9], [-35, -30, -24, -11], [-38, -26, -25, -12])]
    )
    assert float(areas["intsac"]["mean return over training"].split(" ± ")[0]) == pytest.approx(expected, abs=0.01)
    assert areas["intsac"]["vs"] == "ppo" and areas["intsac"]["ratio or difference [95% CI]"].startswith("difference")


def test_where_the_cost_goes(tmp_path):
    env = "PowerGym-13Bus-v0"
    for seed, (vol, ctrl, loss) in enumerate([(-1.0, -2.0, -4.0), (-3.0, -2.0, -4.5)]):
        run = dict(env=env, algo="intsac", seed=seed, timesteps=100, eval_freq=100, eval_episodes=1)
        terms = {"vol_reward": vol, "ctrl_reward": ctrl, "power_loss_ratio": -loss / 10, "converged": 24.0}
        write_atomic(
            result_path(tmp_path, env, "intsac", seed),
            dict(
                format=FORMAT,
                status="done",
                preset="powergym",
                run=run,
                hyperparams={},
                wall_time=1.0,
                curve=[
                    dict(timesteps=100, mean=vol + ctrl + loss, std=0.0, wall=1.0, returns=[vol + ctrl + loss], terms=terms)
                ],
            ),
        )
    curve_result(tmp_path, env, "ppo", 0, [-9.0])  # no terms recorded (an older result file): no row
    text = report.write_report(tmp_path)
    rows = report.parse_table(text, report.TERM_COLUMNS)
    assert [row["algorithm"] for row in rows] == ["intsac"]
    assert rows[0]["final return"] == "-8.25" and rows[0]["seeds"] == "2"
    # the std over seeds is the sample's (ddof 1): sqrt(2) for -1 and -3, sqrt(2) / 4 for -4 and -4.5
    assert rows[0]["voltage violations (vol_reward)"] == "-2 ± 1.4"
    assert rows[0]["control (ctrl_reward)"] == "-2 ± 0"
    assert rows[0]["power losses (the rest)"] == "-4.25 ± 0.35"


def test_statistics():
    assert statistics.interquartile_mean(np.array([100.0, 1.0, 2.0, 3.0, 4.0, -100.0, 5.0, 6.0])) == pytest.approx(3.5)
    assert statistics.interquartile_mean(np.array([1.0, 2.0, 9.0])) == pytest.approx(4.0)
    estimate, low, high = statistics.bootstrap_ci(np.array([2.0, 2.2, 1.8]), np.array([1.0, 1.1, 0.9]), "ratio")
    assert estimate == pytest.approx(2.0) and low < 2.0 < high and 1.5 < low and high < 2.6
    estimate, low, high = statistics.bootstrap_ci(np.array([5.0, 5.0]), np.array([1.0, 3.0]), "difference")
    assert (estimate, low, high) == pytest.approx((3.0, 2.0, 4.0))


@pytest.mark.parametrize(
    "mine, theirs, expected",
    [
        ([2.0, 4.0], [1.0, 3.0], "ratio"),  # both positive: a fraction of the baseline's return
        ([-2.0, -4.0], [-1.0, -3.0], "difference"),  # costs
        ([-100.0, -120.0], [190.0, 200.0], "difference"),  # signs differ: a negative "ratio" would read as nothing
        ([100.0, 120.0], [-150.0, -140.0], "difference"),
    ],
)
def test_ratio_where_both_are_positive_else_difference(tmp_path, mine, theirs, expected):
    assert statistics.ratio_or_difference(np.array(mine), np.array(theirs)) == expected
    for seed, (a, b) in enumerate(zip(mine, theirs)):  # the report's table makes the same choice
        fake_result(tmp_path, "LunarLander-v3", "intsac-cat", seed, a)
        fake_result(tmp_path, "LunarLander-v3", "ppo", seed, b)
    rows = {row["algorithm"]: row for row in report.parse_table(report.write_report(tmp_path))}
    assert rows["intsac-cat"]["vs"] == "ppo"
    assert rows["intsac-cat"]["ratio or difference [95% CI]"].startswith(expected)


def test_result_files_are_checked(tmp_path):
    path = tmp_path / "seed_0.json"
    good = dict(
        format=FORMAT,
        status="done",
        run=dict(env="E", algo="a", seed=0, timesteps=1, eval_freq=1, eval_episodes=1),
        curve=[dict(timesteps=1, mean=1.0, std=0.0, wall=0.1)],
        wall_time=0.1,
    )
    write_atomic(path, good)
    assert read_result(path) == good and not list(tmp_path.glob("*.tmp"))
    for broken, message in [
        ({**good, "status": "running"}, "not finished"),
        ({**good, "curve": []}, "empty"),
        ({**good, "curve": [dict(timesteps=1, mean=float("nan"), std=0.0, wall=0.1)]}, "lacks"),
        ({**good, "format": "other"}, "format"),
    ]:
        write_atomic(path, broken)
        with pytest.raises(InvalidResult, match=message):
            read_result(path)
    path.write_text('{"format": "sb3-intsac-benchmark/1", "status": "do')
    with pytest.raises(InvalidResult, match="not a readable JSON"):
        read_result(path)


def test_report_command_on_an_empty_folder(tmp_path):
    result = subprocess.run(
        [sys.executable, "-m", "benchmarks.report", str(tmp_path)], cwd=REPO, capture_output=True, text=True, timeout=60
    )
    assert result.returncode == 2 and "no finished result file" in result.stderr

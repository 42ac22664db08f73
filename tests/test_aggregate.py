"""benchmarks.aggregate: normalized scores over tasks with rliable's statistics."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("rliable")

from benchmarks import aggregate  # noqa: E402
from benchmarks.runner.results import FORMAT, result_path, write_atomic  # noqa: E402
from benchmarks.runner.tables import read_folders  # noqa: E402

REPO = Path(__file__).resolve().parents[1]
REPS = 200  # bootstrap resamples: enough for the checks, far fewer than the command's default
REFERENCES = {"A-v0": aggregate.Reference(110.0, 1000, "test"), "B-v0": aggregate.Reference(20.0, 1000, "test")}


def fake_result(out: Path, env: str, algo: str, seed: int, returns: list[float]) -> None:
    """A finished run evaluated at 10, 20, ... with these mean returns (one evaluation at 0 for a baseline)."""
    steps = [0] if algo == "random" else [10 * (i + 1) for i in range(len(returns))]
    run = dict(env=env, algo=algo, seed=seed, timesteps=steps[-1], eval_freq=10, eval_episodes=1)
    write_atomic(
        result_path(out, env, algo, seed),
        dict(
            format=FORMAT,
            status="done",
            preset="bullet",
            run=run,
            hyperparams={},
            wall_time=1.0,
            curve=[dict(timesteps=t, mean=m, std=0.0, wall=1.0, returns=[m]) for t, m in zip(steps, returns)],
        ),
    )


def test_final_score_is_the_mean_of_the_last_three_evaluations():
    result = {"curve": [{"mean": value} for value in (100.0, 1.0, 2.0, 6.0)]}
    assert aggregate.final_score(result) == pytest.approx(3.0)
    assert aggregate.final_score({"curve": [{"mean": 4.0}]}) == 4.0


def test_normalized_scores_and_a_reference_below_random():
    np.testing.assert_allclose(aggregate.normalized([10.0, 60.0, 110.0], 10.0, 110.0), [0.0, 0.5, 1.0])
    with pytest.raises(ValueError, match="not above the random policy's"):
        aggregate.normalized([1.0], 5.0, 5.0)


def write_campaign(out: Path) -> None:
    for env, (random, top) in {"A-v0": (10.0, 110.0), "B-v0": (0.0, 20.0)}.items():
        fake_result(out, env, "random", 0, [random])
        for seed in range(4):
            fake_result(out, env, "sac", seed, [random, top * 0.8, top * 0.8 + seed])
            fake_result(out, env, "intsac-d17", seed, [random, top * 0.4, top * 0.4 + seed])
    fake_result(out, "A-v0", "intsac-d17", 4, [0.0, 50.0, 55.0])  # a seed B-v0 lacks: not aggregated


def test_aggregate_numbers(tmp_path):
    write_campaign(tmp_path)
    from benchmarks.runner.tables import group_results, read_folders

    envs = group_results(read_folders([tmp_path])[0])["bullet"]
    numbers = aggregate.aggregate(envs, REFERENCES, reps=REPS)
    rows = {(t["env"], t["algo"]): t for t in numbers["tasks"]}
    # the final score of seed s: the mean of (random, top * f, top * f + s)
    a_sac = [(10.0 + 88.0 + 88.0 + seed) / 3 for seed in range(4)]
    assert rows["A-v0", "sac"]["mean"] == pytest.approx(np.mean(a_sac))
    assert rows["A-v0", "sac"]["std"] == pytest.approx(np.std(a_sac, ddof=1))
    assert rows["A-v0", "sac"]["normalized"] == pytest.approx((np.mean(a_sac) - 10.0) / 100.0)
    assert len(rows["A-v0", "intsac-d17"]["seeds"]) == 5  # the task table has every seed
    assert numbers["aggregates"]["intsac-d17"]["seeds"] == [0, 1, 2, 3]  # the aggregate, those of both tasks
    estimate, low, high = numbers["aggregates"]["sac"]["iqm"]
    assert low <= estimate <= high
    (comparison,) = numbers["comparisons"]
    assert (comparison["x"], comparison["y"]) == ("intsac-d17", "sac")
    ratio, low, high = comparison["iqm_ratio"]
    assert 0.2 < ratio < 0.7 and low <= ratio <= high
    assert comparison["improvement"][0] < 0.2  # d17 is below sac on every task, for nearly every pair of runs
    profile = numbers["profiles"]["sac"]
    assert profile["fraction"][0] == 1.0 and profile["fraction"][-1] == 0.0  # all above 0, none above 1.5


def test_intervals_are_reproducible_and_each_depends_on_its_own_runs(tmp_path):
    from benchmarks.runner.tables import group_results, read_folders

    write_campaign(tmp_path)
    envs = group_results(read_folders([tmp_path])[0])["bullet"]
    np.random.seed(1)
    first = aggregate.aggregate(envs, REFERENCES, reps=REPS)
    np.random.seed(2)  # another global state before the second call: rliable resamples with np.random
    second = aggregate.aggregate(envs, REFERENCES, reps=REPS)
    assert first == second
    np.random.seed(3)
    state = np.random.get_state()
    aggregate.aggregate(envs, REFERENCES, reps=REPS)
    after = np.random.get_state()
    assert after[0] == state[0] and np.array_equal(after[1], state[1]) and after[2:] == state[2:]  # given back
    for env, top in (("A-v0", 110.0), ("B-v0", 20.0)):  # a third learner before sac in the folder's order
        for seed in range(4):
            fake_result(tmp_path, env, "intsac-d9", seed, [0.0, top * 0.3, top * 0.3 + 2 * seed])
    envs = group_results(read_folders([tmp_path])[0])["bullet"]
    third = aggregate.aggregate(envs, REFERENCES, reps=REPS)
    assert set(third["aggregates"]) == {"sac", "intsac-d17", "intsac-d9"}
    for algo in ("sac", "intsac-d17"):
        assert third["aggregates"][algo] == first["aggregates"][algo]
        assert third["profiles"][algo] == first["profiles"][algo]
    assert [c for c in third["comparisons"] if c["x"] == "intsac-d17"] == first["comparisons"]


def test_a_task_without_random_runs_or_reference_is_refused(tmp_path, monkeypatch):
    write_campaign(tmp_path)
    (tmp_path / "B-v0" / "random" / "seed_0.json").unlink()
    monkeypatch.setattr(aggregate, "REFERENCE_SCORES", REFERENCES)
    with pytest.raises(ValueError, match="B-v0 has no 'random' runs"):
        aggregate.write_aggregate([tmp_path], reps=REPS)
    fake_result(tmp_path, "B-v0", "random", 0, [0.0])
    monkeypatch.setattr(aggregate, "REFERENCE_SCORES", {"B-v0": REFERENCES["B-v0"]})
    with pytest.raises(ValueError, match="A-v0 has no reference score"):
        aggregate.write_aggregate([tmp_path], reps=REPS)


def test_the_command_writes_the_report(tmp_path, monkeypatch):
    write_campaign(tmp_path)
    monkeypatch.setattr(aggregate, "REFERENCE_SCORES", REFERENCES)
    text = aggregate.write_aggregate([tmp_path], reps=REPS)
    assert "| intsac-d17 | sac |" in text and (tmp_path / "bullet-aggregate.png").stat().st_size > 0
    numbers = json.loads((tmp_path / "aggregate.json").read_text())
    assert numbers["bullet"]["comparisons"][0]["x"] == "intsac-d17"
    result = subprocess.run(
        [sys.executable, "-m", "benchmarks.aggregate", str(tmp_path), "--reps", "100"],
        cwd=REPO,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == 2 and "A-v0 has no reference score" in result.stderr


def test_envs_choose_the_tasks(tmp_path, monkeypatch):
    write_campaign(tmp_path)
    for seed in range(2):
        fake_result(tmp_path, "B-v0", "intsac-d9", seed, [0.0, 5.0 + seed])  # d9 lacks A-v0: left out, and said
    monkeypatch.setattr(aggregate, "REFERENCE_SCORES", REFERENCES)
    text = aggregate.write_aggregate([tmp_path], reps=REPS)
    assert "intsac-d9 is not aggregated: it has no runs on A-v0" in text
    numbers = json.loads((tmp_path / "aggregate.json").read_text())["bullet"]
    assert set(numbers["aggregates"]) == {"sac", "intsac-d17"}
    text = aggregate.write_aggregate([tmp_path], reps=REPS, envs=["B-v0"])
    numbers = json.loads((tmp_path / "aggregate.json").read_text())["bullet"]
    assert set(numbers["aggregates"]) == {"sac", "intsac-d9", "intsac-d17"}
    assert numbers["aggregates"]["intsac-d17"]["seeds"] == [0, 1, 2, 3] and "not aggregated" not in text
    with pytest.raises(ValueError, match="--envs: no results for C-v0"):
        aggregate.write_aggregate([tmp_path], reps=REPS, envs=["B-v0", "C-v0"])


def test_a_learner_with_one_seed_on_every_task_is_not_aggregated(tmp_path, monkeypatch):
    """With one run per task every bootstrap resample is the same runs: a point, not an interval; it is said."""
    write_campaign(tmp_path)
    for env in REFERENCES:
        fake_result(tmp_path, env, "intsac-d9", 0, [0.0, 5.0])
    monkeypatch.setattr(aggregate, "REFERENCE_SCORES", REFERENCES)
    text = aggregate.write_aggregate([tmp_path], reps=REPS)
    assert "intsac-d9 is not aggregated: it has seed 0 on every task, an interval needs 2" in text
    numbers = json.loads((tmp_path / "aggregate.json").read_text())["bullet"]
    assert set(numbers["aggregates"]) == {"sac", "intsac-d17"} and numbers["too_few_seeds"] == {"intsac-d9": [0]}
    assert "| intsac-d9 (" not in text and "| intsac-d9 | sac |" not in text  # in no aggregate or comparison row
    for env in REFERENCES:  # a second seed everywhere: aggregated
        fake_result(tmp_path, env, "intsac-d9", 1, [0.0, 6.0])
    numbers = aggregate.aggregate(aggregate.group_results(read_folders([tmp_path])[0])["bullet"], REFERENCES, reps=REPS)
    assert numbers["aggregates"]["intsac-d9"]["seeds"] == [0, 1] and not numbers["too_few_seeds"]

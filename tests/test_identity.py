"""SB3's identity tasks at SB3's test budgets, with IntegerSAC's defaults: the bar of SB3's tests/test_identity.py.

SB3's bar is a mean reward of 90% of the maximum over 20 deterministic episodes. The tasks, budgets and scoring
are those of ``benchmarks/identity.py`` (which runs them over seeds and settings); here one seed each, with the
defaults a user gets. The masked tasks (sb3-contrib's envs, which do not check their masks) count the invalid
integers they receive in training and evaluation: none may come.
"""

import pytest

from benchmarks.identity import BAR, run_one


@pytest.mark.slow
@pytest.mark.parametrize("task", ["discrete", "multibinary", "box-d9", "box-d17", "masked", "masked-multidiscrete"])
def test_identity_tasks_reach_sb3s_bar_with_the_defaults(task):
    result = run_one(task, "defaults", seed=0)
    assert result["mean"] >= BAR / 100 * result["maximum"], result["rewards"]
    assert result["invalid_actions"] == dict(training=0, evaluation=0)


@pytest.mark.slow
def test_unordered_choices_need_the_categorical_critic():
    """IdentityEnvMultiDiscrete: two unordered choices; the categorical critic reaches the bar, and its probe says why."""
    result = run_one("multidiscrete", "start 0.1, categorical", seed=0)
    assert result["mean"] >= BAR / 100 * result["maximum"], result["rewards"]
    assert result["categorical"] == [0, 1]
    assert result["probe"]["critic_right"] >= 0.9 and result["probe"]["step_right"] >= 0.9


def test_the_benchmark_writes_its_runs_and_table_and_skips_finished_runs(tmp_path, capsys):
    from benchmarks import identity

    argv = ["--tasks", "box-d9", "--settings", "start 0.1, ordinal", "--seeds", "1", "--workers", "1",
            "--out", str(tmp_path)]
    identity.main(argv)
    run = tmp_path / "box-d9" / "start_0.1_ordinal" / "seed_0.json"
    assert run.exists() and "| box-d9 | 700 | start 0.1, ordinal | 1 |" in (tmp_path / "table.md").read_text()
    written = run.stat().st_mtime_ns
    identity.main(argv)
    assert "0 runs to do" in capsys.readouterr().out and run.stat().st_mtime_ns == written

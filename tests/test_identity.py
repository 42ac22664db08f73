"""SB3's identity tasks at SB3's test budgets reach the bar of SB3's tests/test_identity.py.

SB3's bar is a mean reward of 90% of the maximum over 20 deterministic episodes. The tasks, budgets and scoring
are those of ``benchmarks/probes/identity.py`` (which runs them over seeds and settings); here one seed each, with the
defaults a user gets, and ``categorical=True`` for the MultiDiscrete ones (unordered choices, where MultiDiscrete's
default is the paper's ordinal critic input). The masked tasks (sb3-contrib's envs, which do not check their
masks) count the invalid integers they receive in training and evaluation: none may come.
"""

import pytest

from benchmarks.probes.identity import BAR, run_one


# MultiDiscrete keeps the paper's ordinal default (its integers are often ordered: taps, grid points); SB3's
# identity tasks on it are unordered choices, so they are run as a user with unordered choices would: categorical
@pytest.mark.slow
@pytest.mark.parametrize("task, setting", [
    ("discrete", "defaults"),  # Discrete: categorical by default
    ("multibinary", "defaults"),
    ("box-d9", "defaults"),
    ("box-d17", "defaults"),
    ("masked", "defaults"),
    ("multidiscrete", "start 0.1, categorical"),
    ("masked-multidiscrete", "start 0.1, categorical"),
])  # fmt: skip
def test_identity_tasks_reach_sb3s_bar(task, setting):
    result = run_one(task, setting, seed=0)
    assert result["mean"] >= BAR / 100 * result["maximum"], result["rewards"]
    assert result["invalid_actions"] == dict(training=0, evaluation=0)
    if result["probe"] is not None:  # the critic ranks the right integer first, and the actor's step follows it
        assert result["probe"]["critic_right"] >= 0.9 and result["probe"]["step_right"] >= 0.9, result["probe"]


def test_the_benchmark_writes_its_runs_and_table_and_skips_finished_runs(tmp_path, capsys):
    from benchmarks.probes import identity

    argv = ["--tasks", "box-d9", "--settings", "start 0.1, ordinal", "--seeds", "1", "--workers", "1", "--out", str(tmp_path)]
    identity.main(argv)
    run = tmp_path / "box-d9" / "start_0.1_ordinal" / "seed_0.json"
    assert run.exists() and "| box-d9 | 700 | start 0.1, ordinal | 1 |" in (tmp_path / "table.md").read_text()
    written = run.stat().st_mtime_ns
    identity.main(argv)
    assert "0 runs to do" in capsys.readouterr().out and run.stat().st_mtime_ns == written

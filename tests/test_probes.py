"""The PowerGym probes behind the docs' numbers (``benchmarks.probes.feeder_cost``, ``benchmarks.probes.oracle_search``),
at tiny budgets: they run, and what they write is what they measured."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("dss", reason="the PowerGym envs need the powergym extra (dss-python)")


def test_feeder_cost_times_each_feeder(tmp_path, data_dir, monkeypatch):
    from benchmarks.probes import feeder_cost

    monkeypatch.setenv("SB3_INTSAC_POWERGYM_DATA", str(data_dir))
    out = tmp_path / "cost.json"
    feeder_cost.main(["--feeders", "13Bus", "34Bus", "--rounds", "1", "--gradient-steps", "2", "--env-steps", "3",
                      "--batch-size", "8", "--out", str(out)])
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

    rows = [dict(day=d, controller=c, seconds=1.0, **{"return": r})
            for d, c, r in ((1, "dss", -5.0), (3, "dss", -6.0), (1, "oracle", -4.0), (3, "oracle", -5.0))]
    lines = oracle_search.table(rows).splitlines()
    assert lines[0] == "| controller | day 1 | day 3 | mean | seconds a day |"
    assert lines[2:] == ["| dss | -5.000 | -6.000 | -5.500 | 1.0 |", "| oracle | -4.000 | -5.000 | -4.500 | 1.0 |"]

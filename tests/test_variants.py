"""Env settings in the benchmark runner (``--env-kwargs``), the info terms each evaluation records, and the
comparison of results folders that differ in an env setting (``benchmarks.variants``)."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from benchmarks import compare, report, variants
from benchmarks.runner import statistics
from benchmarks.runner.results import FORMAT, read_result, result_path, write_atomic
from benchmarks.runner.spec import env_kwarg
from benchmarks.runner.zoo import EpisodeTerms
from sb3_intsac.envs.powergym.env import reward_weights
from sb3_intsac.zoo import MASK_WRAPPER

REPO = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(Path(__file__).resolve().parent))
from conftest import TIMEOUT, assert_ok, compare_command, environment  # noqa: E402


@pytest.mark.parametrize(
    "text, expected",
    [
        ("max_tap_change=2", ("max_tap_change", 2)),
        ("scale=1.5", ("scale", 1.5)),
        ("dss_control=True", ("dss_control", True)),
        ("load_profiles=fit", ("load_profiles", "fit")),
        ("x=[0, 1]", ("x", [0, 1])),
        ("x=None", ("x", None)),
    ],
)
def test_env_kwargs_are_python_literals(text, expected):
    assert env_kwarg(text) == expected


@pytest.mark.parametrize("argv", [["--env-kwargs", "max_tap_change"], ["--env-kwargs", "2=3"], ["--env-kwargs", "a=1", "a=2"]])
def test_malformed_env_kwargs_are_refused(argv, capsys):
    with pytest.raises(SystemExit) as exit_info:
        compare.parse_args(argv)
    assert exit_info.value.code == 2 and "--env-kwargs" in capsys.readouterr().err


def test_env_kwargs_reach_training_and_evaluation(tmp_path, powergym_data_env):
    runs = compare.make_runs(
        compare.parse_args(
            [
                "--envs",
                "PowerGym-13Bus-v0",
                "--algos",
                "intsac",
                "--seeds",
                "1",
                "--env-kwargs",
                "max_tap_change=2",
                "--out",
                str(tmp_path),
            ]
        )
    )
    assert runs[0].env_kwargs == {"max_tap_change": 2}
    assert runs[0].eval_env_kwargs == {"max_tap_change": 2, "load_profiles": "test"}  # still the test days
    with pytest.raises(ValueError, match="no_such_keyword"):  # refused before any run starts
        compare.make_runs(
            compare.parse_args(
                [
                    "--envs",
                    "PowerGym-13Bus-v0",
                    "--algos",
                    "intsac",
                    "--out",
                    str(tmp_path),
                    "--env-kwargs",
                    "no_such_keyword=1",
                ]
            )
        )
    with pytest.raises(ValueError, match="max_tap_change"):
        compare.make_runs(
            compare.parse_args(
                [
                    "--envs",
                    "PowerGym-13Bus-v0",
                    "--algos",
                    "intsac",
                    "--out",
                    str(tmp_path),
                    "--env-kwargs",
                    "max_tap_change=0",
                ]
            )
        )


def test_episode_terms_sum_each_episode_and_average_over_episodes():
    terms = EpisodeTerms()
    # two envs; env 0 finishes episodes of 2 and 1 steps, env 1 one of 3 steps and one cut short
    steps = [
        (0, {"a": 1.0, "b": True, "text": "x"}, False),
        (1, {"a": 10.0, "b": False}, False),
        (0, {"a": 2.0, "b": np.bool_(True)}, True),
        (1, {"a": np.float32(20.0), "b": True}, False),
        (0, {"a": 4.0, "b": False}, True),
        (1, {"a": 30.0, "b": True}, True),
        (1, {"a": 99.0, "b": True}, False),
    ]
    for i, info, done in steps:
        terms({"i": i, "info": info, "done": done}, {})
    taken = terms.take()
    assert taken == pytest.approx({"a": (3.0 + 4.0 + 60.0) / 3, "b": (2 + 0 + 2) / 3})
    assert terms.take() == {}  # forgotten, the episode cut short too


def test_evaluations_record_the_terms_of_the_env(tmp_path, data_dir):
    """A real sweep with a tap limit: the terms add up to the return, and the limit binds the evaluation env."""
    out = tmp_path / "tap1"
    result = subprocess.run(
        compare_command(
            out,
            "--envs",
            "PowerGym-13Bus-v0",
            "--algos",
            "intsac",
            "random",
            "--seeds",
            "1",
            "--timesteps",
            "100",
            "--eval-freq",
            "100",
            "--eval-episodes",
            "2",
            "--workers",
            "1",
            "--env-kwargs",
            "max_tap_change=1",
        ),
        cwd=REPO,
        env=environment(data_dir),
        capture_output=True,
        text=True,
        timeout=TIMEOUT,
    )
    assert_ok(result)
    power_w = reward_weights("13Bus")["power_w"]
    for algo in ("intsac", "random"):
        data = read_result(result_path(out, "PowerGym-13Bus-v0", algo, 0))
        assert data["run"]["env_kwargs"] == {"max_tap_change": 1}
        for point in data["curve"]:
            terms = point["terms"]
            assert point["mean"] == pytest.approx(
                -power_w * terms["power_loss_ratio"] + terms["vol_reward"] + terms["ctrl_reward"], abs=1e-6
            )
            # 24 hours, at most one tap per hour per regulator (unlimited, random actions move many)
            assert 0 <= terms["av_reg_err"] <= 24 and terms["converged"] == 24
        if algo == "intsac":  # trained with the limit's masks
            assert data["hyperparams"]["env_wrapper"][-1] == MASK_WRAPPER  # after the entry's own wrappers


def fake_result(out: Path, algo: str, seed: int, final: float, terms: dict[str, float]) -> None:
    run = dict(env="PowerGym-13Bus-v0", algo=algo, seed=seed, timesteps=10, eval_freq=10, eval_episodes=1)
    write_atomic(
        result_path(out, run["env"], algo, seed),
        dict(
            format=FORMAT,
            status="done",
            preset="quick",
            run=run,
            hyperparams={},
            wall_time=1.0,
            curve=[dict(timesteps=10, mean=final, std=0.0, wall=1.0, returns=[final], terms=terms)],
        ),
    )


def test_variants_table_compares_with_the_reference(tmp_path, capsys):
    free, limited = tmp_path / "free", tmp_path / "limited"
    for seed, (a, b) in enumerate([(-6.0, -5.0), (-8.0, -5.5), (-7.0, -4.5)]):
        fake_result(free, "intsac", seed, a, {"ctrl_reward": a / 2, "vol_reward": -1.0})
        fake_result(limited, "intsac", seed, b, {"ctrl_reward": b / 4, "vol_reward": -2.0})
    fake_result(free, "ppo", 0, -9.0, {"ctrl_reward": -1.0, "vol_reward": -1.0})  # not in every variant
    variants.main(["no limit=" + str(free), "limit=" + str(limited), "--out", str(tmp_path / "cmp")])
    text = (tmp_path / "cmp" / "table.md").read_text()
    assert text in capsys.readouterr().out
    columns = (
        "env",
        "algorithm",
        "variant",
        "seeds",
        "steps",
        "final return",
        "difference [95% CI]",
        "mean return over training",
        "ctrl_reward",
        "vol_reward",
    )
    rows = report.parse_table(text, columns)
    assert [(row["algorithm"], row["variant"]) for row in rows] == [("intsac", "no limit"), ("intsac", "limit")]
    estimate, low, high = statistics.bootstrap_ci(np.array([-5.0, -5.5, -4.5]), np.array([-6.0, -8.0, -7.0]), "difference")
    assert rows[1]["difference [95% CI]"] == f"{estimate:+.3f} [{low:+.3f}, {high:+.3f}]"
    assert rows[0]["final return"] == f"{-7.0:.3f} ± {np.std([-6.0, -8.0, -7.0], ddof=1):.3f}"
    assert rows[1]["ctrl_reward"] == f"{-1.25:.3f} ± {np.std([-1.25, -1.375, -1.125], ddof=1):.3f}"
    assert rows[1]["mean return over training"] == rows[1]["final return"]  # one evaluation: its return
    with open(tmp_path / "cmp" / "variants.csv", newline="") as file:
        table = list(csv.DictReader(file))
    assert len(table) == 6 and {row["variant"] for row in table} == {"no limit", "limit"}
    assert float(table[0]["final_return"]) == -6.0 and float(table[0]["ctrl_reward"]) == -3.0


def test_variants_refuse_what_cannot_be_compared(tmp_path, capsys):
    fake_result(tmp_path / "a", "intsac", 0, -1.0, {"x": 1.0})
    fake_result(tmp_path / "b", "ppo", 0, -1.0, {"x": 1.0})
    for argv, message in [
        ([f"a={tmp_path / 'a'}", f"b={tmp_path / 'b'}"], "no env and algorithm has results in every"),
        ([f"a={tmp_path / 'a'}", f"b={tmp_path / 'empty'}"], "no finished result file"),
        ([f"a={tmp_path / 'a'}", f"b={tmp_path / 'a'}", "--terms", "y"], "not recorded by every run"),
    ]:
        with pytest.raises(SystemExit) as exit_info:
            variants.main([*argv, "--out", str(tmp_path / "cmp")])
        assert exit_info.value.code == 2 and message in capsys.readouterr().err
    with pytest.raises(SystemExit):
        variants.main([f"a={tmp_path / 'a'}", f"a={tmp_path / 'a'}", "--out", str(tmp_path / "cmp")])
    assert "different labels" in capsys.readouterr().err


def test_publish_writes_the_results_as_if_the_sweep_had_written_them_there(tmp_path):
    from benchmarks import publish

    home, source = tmp_path / "home", tmp_path / "campaign" / "tap2"
    fake_result(source, "intsac", 0, -5.0, {"ctrl_reward": -1.0})
    path = result_path(source, "PowerGym-13Bus-v0", "intsac", 0)
    data = read_result(path)
    data["command"] = ["python", "-m", "benchmarks.compare", "--seeds", "1", "--out", str(source)]
    data["run"]["checkpoint"] = {"every": 10000, "run_dir": str(home / ".cache" / "sb3_intsac" / "x" / "seed_0-ab")}
    write_atomic(path, data)
    (source / "PowerGym-13Bus-v0" / "intsac" / "seed_1.json").write_text("{not json")  # left out, named
    dest = Path("docs") / "benchmarks" / "tap_rate" / "tap2"
    written = publish.publish(source, tmp_path / dest, home=home)
    assert written == [result_path(tmp_path / dest, "PowerGym-13Bus-v0", "intsac", 0)]
    copy = read_result(written[0])
    assert copy["command"][-2:] == ["--out", (tmp_path / dest).as_posix()]
    assert copy["run"]["checkpoint"] == {"every": 10000, "run_dir": "~/.cache/sb3_intsac/x/seed_0-ab"}
    assert copy["curve"] == data["curve"] and copy["run"]["env"] == data["run"]["env"]
    assert str(tmp_path) not in copy["run"]["checkpoint"]["run_dir"]
    original = read_result(path)  # the source is left as it was
    assert original["command"][-1] == str(source)
    # a campaign's own checkpoint folder (outside the home folder) names that machine: it is not published
    elsewhere = tmp_path / "disk" / "ckpt"
    data["command"] = [*data["command"], "--checkpoint-dir", str(elsewhere)]
    data["run"]["checkpoint"] = {"every": 10000, "run_dir": str(elsewhere / "PowerGym-13Bus-v0" / "seed_0-ab")}
    write_atomic(path, data)
    copy = read_result(publish.publish(source, tmp_path / dest, home=home)[0])
    assert "--checkpoint-dir" not in copy["command"] and str(tmp_path / "disk") not in json.dumps(copy)
    assert copy["run"]["checkpoint"]["run_dir"] == "<checkpoint-dir>/PowerGym-13Bus-v0/seed_0-ab"
    with pytest.raises(SystemExit) as exit_info:
        publish.main([str(tmp_path / "nothing"), str(tmp_path / dest)])
    assert exit_info.value.code == 2


@pytest.mark.parametrize(
    "entry, published",
    [
        ("campaign/docs/tuning/x.yml", "docs/tuning/x.yml"),  # in the checkout the sweep ran from: relative to it
        ("home/tuning/x.yml", "~/tuning/x.yml"),
        ("disk/x.yml", None),  # anywhere else on that machine: refused, and nothing is written
    ],
)
def test_publish_names_no_path_of_the_machine_in_the_command(tmp_path, entry, published):
    from benchmarks import publish

    home, root, source = tmp_path / "home", tmp_path / "campaign", tmp_path / "results" / "run"
    fake_result(source, "intsac", 0, -5.0, {"ctrl_reward": -1.0})
    path = result_path(source, "PowerGym-13Bus-v0", "intsac", 0)
    data = read_result(path)
    data["command"] = ["python", "-m", "benchmarks.compare", "--entry", str(tmp_path / entry), "--out", str(source)]
    write_atomic(path, data)
    dest = tmp_path / "docs" / "run"
    if published is None:
        with pytest.raises(ValueError, match=f"names {tmp_path / entry}, a path of the machine"):
            publish.publish(source, dest, home=home, root=root)
        assert not dest.exists()
    else:
        copy = read_result(publish.publish(source, dest, home=home, root=root)[0])
        assert copy["command"][3:5] == ["--entry", published]


@pytest.mark.parametrize(
    "field, value", [("env", ".."), ("algo", ".."), ("algo", "a/../../b"), ("seed", "../x"), ("algo", "")]
)
def test_publish_refuses_a_result_whose_run_names_a_path_outside_dest(tmp_path, field, value, capsys):
    """A result file whose run's env, algorithm or seed would put its copy outside DEST is left out, named."""
    from benchmarks import publish

    source, dest = tmp_path / "campaign" / "run", tmp_path / "docs" / "run"
    fake_result(source, "intsac", 0, -5.0, {"ctrl_reward": -1.0})
    path = result_path(source, "PowerGym-13Bus-v0", "intsac", 0)
    data = read_result(path)
    data["run"][field] = value
    write_atomic(path, data)
    with pytest.raises(SystemExit):
        publish.main([str(source), str(dest)])
    err = capsys.readouterr().err
    assert str(path) in err and "not a" in err
    assert not any(p.is_file() for p in tmp_path.rglob("*.json") if p != path)  # nothing written anywhere
    with pytest.raises(ValueError, match="is not a folder name|is not a whole number"):
        result_path(
            dest, *[value if key == field else default for key, default in (("env", "E-v0"), ("algo", "a"), ("seed", 0))]
        )

"""The benchmark runner (``benchmarks.compare`` and ``benchmarks.runner``), with tiny budgets.

The sweeps run as subprocesses, as a user runs them: the quick preset end to end (runs, skips finished runs,
report, table read back), a runner killed mid-sweep and resumed, corrupt and half-written result files redone,
and the Ray path on a local Ray instance.
"""

import argparse
import contextlib
import io
import json
import os
import pickle
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from conftest import (
    REPO,
    TIMEOUT,
    TINY,
    assert_ok,
    compare_command,
    environment,
    expected_files,
    run_compare,
)

from benchmarks import compare, report
from benchmarks.runner.algos import parse_algo
from benchmarks.runner.bookkeeping import finish, steps_trained_here
from benchmarks.runner.results import FORMAT, read_result, result_path, write_atomic
from benchmarks.runner.spec import checkpoint_spec, entry_hyperparams, spec_key
from benchmarks.runner.train import run_one
from benchmarks.runner.zoo import BenchmarkExperimentManager, experiment_manager, scaled_update_schedule
from sb3_intsac import zoo

QUICK = {
    "Pendulum-v1": ["sac", "intsac-d9", "intsac-d17", "random"],
    "PowerGym-13Bus-v0": ["intsac", "ppo", "random", "dss"],
}


@pytest.fixture(scope="module")
def quick_sweep(tmp_path_factory, data_dir) -> tuple[Path, subprocess.CompletedProcess]:
    """The quick preset, 2 seeds, tiny budgets; shared by the tests below."""
    out = tmp_path_factory.mktemp("quick")
    result = run_compare(out, data_dir, "--preset", "quick", "--seeds", "2", "--workers", "2", *TINY)
    assert_ok(result)
    return out, result


def test_quick_preset_runs_every_run_and_reports(quick_sweep):
    out, result = quick_sweep
    assert "16 runs" in result.stdout and "[16/16]" in result.stdout and "ETA" in result.stdout
    for path in expected_files(out, QUICK, 2):
        data = read_result(path)
        run = data["run"]
        assert data["format"] == FORMAT and data["preset"] == "quick" and path.parent.name == run["algo"]
        assert data["versions"]["stable-baselines3"] and data["command"][:3] == ["python", "-m", "benchmarks.compare"]
        steps = [point["timesteps"] for point in data["curve"]]
        if run["algo"] in ("random", "dss"):
            assert steps == [0]
        else:
            assert steps == sorted(steps) and steps[0] >= 100 and steps[-1] >= 200
            assert all(len(point["returns"]) == 2 for point in data["curve"])
    # the grid reached the constructor; PPO has no update-to-data ratio
    assert read_result(result_path(out, "Pendulum-v1", "intsac-d9", 0))["hyperparams"]["n_bins"] == 9
    assert read_result(result_path(out, "Pendulum-v1", "intsac-d17", 1))["hyperparams"]["n_bins"] == 17
    assert read_result(result_path(out, "PowerGym-13Bus-v0", "ppo", 0))["hyperparams"].get("update_to_data") is None
    # OpenDSS's controllers beat uniform random actions on every seed (a real baseline, not a placeholder)
    for seed in range(2):
        dss = read_result(result_path(out, "PowerGym-13Bus-v0", "dss", seed))["curve"][0]["mean"]
        random = read_result(result_path(out, "PowerGym-13Bus-v0", "random", seed))["curve"][0]["mean"]
        assert dss > random
    assert (out / "quick.png").stat().st_size > 10_000


def test_table_reads_back_to_the_result_files(quick_sweep):
    out, result = quick_sweep
    text = (out / "table.md").read_text()
    assert text in result.stdout  # the summary printed at the end is the table
    rows = report.parse_table(text)
    assert [(row["env"], row["algorithm"]) for row in rows] == [(e, a) for e, algos in QUICK.items() for a in algos]
    by_name = {(row["env"], row["algorithm"]): row for row in rows}
    for (env, algo), row in by_name.items():
        finals = np.array([read_result(result_path(out, env, algo, s))["curve"][-1]["mean"] for s in range(2)])
        mean, std = row["final return"].split(" ± ")
        assert row["seeds"] == "2"
        assert float(mean) == pytest.approx(finals.mean(), rel=1e-3, abs=1e-3)
        assert float(std) == pytest.approx(finals.std(ddof=1), rel=1e-2, abs=1e-3)
        assert float(row["IQM"]) == pytest.approx(finals.mean(), rel=1e-3, abs=1e-3)  # 2 seeds: nothing cut
    assert by_name[("Pendulum-v1", "intsac-d9")]["vs"] == "sac"
    assert by_name[("PowerGym-13Bus-v0", "intsac")]["vs"] == "ppo"
    kind, numbers = by_name[("PowerGym-13Bus-v0", "intsac")]["ratio or difference [95% CI]"].split(" ", 1)
    estimate, low, high = (float(x) for x in numbers.replace("[", "").replace("]", "").replace(",", "").split())
    assert kind == "difference" and low <= estimate <= high
    intsac, ppo = (float(by_name[("PowerGym-13Bus-v0", a)]["final return"].split(" ± ")[0]) for a in ("intsac", "ppo"))
    assert estimate == pytest.approx(intsac - ppo, rel=1e-3, abs=1e-2)
    assert by_name[("Pendulum-v1", "sac")]["UTD"] == "1" and by_name[("PowerGym-13Bus-v0", "dss")]["UTD"] == "-"
    # the CSV holds every evaluation of every run
    lines = (out / "curves.csv").read_text().splitlines()
    n_points = sum(len(read_result(path)["curve"]) for path in expected_files(out, QUICK, 2))
    assert lines[0].startswith("preset,env,algo,seed,timesteps") and len(lines) == 1 + n_points


def test_second_call_skips_finished_runs_and_redoes_broken_files(quick_sweep, data_dir):
    out, _ = quick_sweep
    files = expected_files(out, QUICK, 2)
    before = {path: path.stat().st_mtime_ns for path in files}
    result = run_compare(out, data_dir, "--preset", "quick", "--seeds", "2", *TINY)
    assert_ok(result)
    assert "16 finished, 0 to do" in result.stdout
    assert {path: path.stat().st_mtime_ns for path in files} == before

    # a corrupt file, a half-written one and an unfinished one are detected and redone; the rest is kept
    corrupt = result_path(out, "Pendulum-v1", "random", 1)
    half = result_path(out, "PowerGym-13Bus-v0", "dss", 0)
    unfinished = result_path(out, "Pendulum-v1", "random", 0)
    corrupt.write_bytes(b"\x00\xff garbage")
    half.write_text(half.read_text()[: len(half.read_text()) // 2])
    unfinished.write_text(json.dumps({**json.loads(unfinished.read_text()), "status": "running"}))
    result = run_compare(out, data_dir, "--preset", "quick", "--seeds", "2", *TINY)
    assert_ok(result)
    assert "13 finished, 3 to do" in result.stdout
    assert result.stdout.count("invalid result, redoing the run") == 3
    for path in (corrupt, half, unfinished):
        assert read_result(path)["status"] == "done"
    assert all(path.stat().st_mtime_ns == before[path] for path in files if path not in (corrupt, half, unfinished))


def test_other_settings_are_refused_not_mixed(quick_sweep, data_dir):
    out, _ = quick_sweep
    for changed, difference in (
        (["--timesteps", "100", "--eval-freq", "100"], "timesteps 200 (asked 100)"),
        (["--timesteps", "200", "--eval-freq", "50"], "eval_freq 100 (asked 50)"),
    ):
        result = run_compare(out, data_dir, "--preset", "quick", "--seeds", "2", *changed, "--eval-episodes", "2")
        assert result.returncode == 2
        assert "other settings" in result.stderr and difference in result.stderr


@pytest.mark.parametrize("problem", ["file", "read-only"])
def test_an_output_folder_that_cannot_be_written_is_refused_before_any_run(tmp_path, data_dir, problem):
    target = tmp_path / "target"
    if problem == "file":
        target.write_text("not a folder")
    else:
        target.mkdir()
        target.chmod(0o500)
        if os.access(target, os.W_OK):  # root writes anywhere
            pytest.skip("this user can write into a read-only folder")
    for option in ("--out", "--checkpoint-dir"):
        out = target if option == "--out" else tmp_path / "out"
        command = [*compare_command(out, "--envs", "Pendulum-v1", "--algos", "random", "--seeds", "1")]
        if option == "--checkpoint-dir":
            command[command.index("--checkpoint-dir") + 1] = str(target)
        result = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True, timeout=TIMEOUT)
        assert result.returncode == 2, result.stderr
        assert f"argument {option}" in result.stderr and str(target) in result.stderr
        assert "runs in" not in result.stdout  # nothing started
    if target.is_dir():
        target.chmod(0o700)


def test_resume_after_killing_the_runner(tmp_path, data_dir):
    out = tmp_path / "killed"
    args = ("--envs", "Pendulum-v1", "--algos", "intsac-d9", "--seeds", "3", "--workers", "1", *TINY)
    runner = subprocess.Popen(
        compare_command(out, *args),
        cwd=REPO,
        env=environment(data_dir),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    files = expected_files(out, {"Pendulum-v1": ["intsac-d9"]}, 3)
    deadline = time.time() + TIMEOUT
    try:
        while not any(path.exists() for path in files) and time.time() < deadline and runner.poll() is None:
            time.sleep(0.05)
    finally:
        os.killpg(runner.pid, signal.SIGKILL)  # the runner and its worker, mid-sweep
        runner.wait()
    finished = [path for path in files if path.exists()]
    assert 1 <= len(finished) < len(files), "the runner must be killed after its first run, before its last"
    kept = {path: path.read_bytes() for path in finished}
    result = run_compare(out, data_dir, *args)
    assert_ok(result)
    assert f"{len(finished)} finished, {len(files) - len(finished)} to do" in result.stdout
    assert all(path.read_bytes() == content for path, content in kept.items())
    assert all(read_result(path)["status"] == "done" for path in files)
    assert not list(out.rglob("*.tmp"))


def _children(pid: int) -> list[int]:
    """The pids of the live processes whose parent is ``pid`` (from /proc)."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:  # gone meanwhile
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


def _alive(pid: int) -> bool:
    try:
        return (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


@pytest.mark.skipif(not Path("/proc/self/stat").exists(), reason="reads the process table from /proc")
def test_a_killed_runner_leaves_no_worker_training(tmp_path, data_dir):
    """Only the runner is killed: its worker must not train on, orphaned (a re-run would train that run twice)."""
    out = tmp_path / "orphans"
    args = (
        "--envs",
        "Pendulum-v1",
        "--algos",
        "intsac-d9",
        "--seeds",
        "1",
        "--workers",
        "1",
        "--timesteps",
        "100000",
        "--eval-freq",
        "100000",
        "--checkpoint-every",
        "0",
    )
    runner = subprocess.Popen(
        compare_command(out, *args),
        cwd=REPO,
        env=environment(data_dir),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    try:
        deadline = time.time() + 60
        while not _children(runner.pid) and time.time() < deadline and runner.poll() is None:
            time.sleep(0.05)
        workers = _children(runner.pid)
        assert workers, "the runner started no worker"
        time.sleep(1)  # the worker is training (100000 steps: far from done)
        assert all(_alive(pid) for pid in workers)
        runner.kill()  # SIGKILL, the runner only (not its process group): nothing of it can clean up
        runner.wait(timeout=30)
        deadline = time.time() + 10
        while any(_alive(pid) for pid in workers) and time.time() < deadline:
            time.sleep(0.1)
        assert not any(_alive(pid) for pid in workers), "a worker trains on after its runner was killed"
    finally:
        with contextlib.suppress(ProcessLookupError):
            os.killpg(runner.pid, signal.SIGKILL)


@pytest.mark.parametrize("how", ["sigterm-to-the-runner", "ctrl-c-to-its-group"])
def test_a_stopped_sweep_saves_each_runs_checkpoint_and_starts_no_other(tmp_path, data_dir, how):
    """timeout, Slurm, docker stop send SIGTERM to the runner; a terminal's Ctrl-C sends SIGINT to its group."""
    import threading

    from benchmarks.runner import checkpoint as ckpt

    out = tmp_path / "stopped"
    args = [
        "--envs",
        "Pendulum-v1",
        "--algos",
        "intsac-d9",
        "--seeds",
        "2",
        "--workers",
        "1",
        "--timesteps",
        "100000",
        "--eval-freq",
        "200",
        "--eval-episodes",
        "1",
        "--checkpoint-every",
        "100000",
    ]
    runner = subprocess.Popen(
        compare_command(out, *args),
        cwd=REPO,
        env=environment(data_dir),
        text=True,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        start_new_session=True,
    )
    watchdog = threading.Timer(TIMEOUT, lambda: os.killpg(runner.pid, signal.SIGKILL))
    watchdog.start()
    output = []
    try:
        assert runner.stdout is not None
        for line in runner.stdout:  # the first evaluation's line: seed 0 is training
            output.append(line)
            if ": 200/100000 steps" in line:
                if how == "sigterm-to-the-runner":
                    runner.send_signal(signal.SIGTERM)
                else:
                    os.killpg(runner.pid, signal.SIGINT)
                break
        output.append(runner.stdout.read())
        returncode = runner.wait()
    finally:
        watchdog.cancel()
    text = "".join(output)
    assert returncode == 1, text[-3000:]
    assert "stopping; each run in progress saves its checkpoint" in text
    assert "seed 0: stopped by SIGTERM at" in text and "its checkpoint continues it" in text
    assert "seed 1: not started: the sweep was stopped" in text
    assert "re-run the same command" in text and "no report" in text and "error:" not in text
    spec = checkpoint_spec(compare.make_runs(compare.parse_args(args))[0])
    saved = ckpt.checkpoints(ckpt.run_checkpoint_dir(tmp_path / "stopped-checkpoints", spec))
    assert len(saved) == 1 and 200 <= int(saved[0].name.removeprefix("step_")) < 100000
    assert not result_path(out, "Pendulum-v1", "intsac-d9", 0).exists()
    assert not result_path(out, "Pendulum-v1", "intsac-d9", 1).exists()


def test_a_killed_run_continues_from_its_checkpoint_and_can_be_extended(tmp_path, data_dir):
    from stable_baselines3.common.save_util import load_from_zip_file

    from benchmarks.runner import checkpoint as ckpt

    out = tmp_path / "killed"
    args = [
        "--envs",
        "Pendulum-v1",
        "--algos",
        "intsac-d9",
        "--seeds",
        "1",
        "--workers",
        "1",
        "--timesteps",
        "400",
        "--eval-freq",
        "200",
        "--eval-episodes",
        "2",
        "--checkpoint-every",
        "200",
    ]
    spec = checkpoint_spec(compare.make_runs(compare.parse_args(args))[0])
    run_dir = ckpt.run_checkpoint_dir(tmp_path / "killed-checkpoints", spec)
    runner = subprocess.Popen(
        compare_command(out, *args),
        cwd=REPO,
        env=environment(data_dir),
        stdout=subprocess.DEVNULL,
        stderr=subprocess.DEVNULL,
        start_new_session=True,
    )
    deadline = time.time() + TIMEOUT
    try:
        while not ckpt.checkpoints(run_dir) and time.time() < deadline and runner.poll() is None:
            time.sleep(0.05)
    finally:
        os.killpg(runner.pid, signal.SIGKILL)  # the runner and its worker, mid-run
        runner.wait()
    result_file = result_path(out, "Pendulum-v1", "intsac-d9", 0)
    assert ckpt.checkpoints(run_dir) and not result_file.exists(), "killed after a checkpoint, before the end"
    saved = int(ckpt.checkpoints(run_dir)[0].name.removeprefix("step_"))

    result = run_compare(out, data_dir, *args)
    assert_ok(result)
    assert f"resuming at {saved}/400 steps" in result.stdout
    data = read_result(result_file)
    assert data["resumed_from"] == [saved] and data["extension"] is None  # resumed within its budget
    assert [point["timesteps"] for point in data["curve"]] == [200, 400]  # no evaluation lost or repeated
    final = ckpt.checkpoints(run_dir)[0]
    assert final.name == "step_400"
    model_data, params, _ = load_from_zip_file(final / "model.zip")
    assert model_data["num_timesteps"] == 400
    # The optimizers went on: Adam has counted every gradient step since the start (learning_starts is 100)
    assert all(state["step"] == model_data["_n_updates"] for state in params["actor.optimizer"]["state"].values())
    assert model_data["_n_updates"] >= 400 - 100 - 1
    with open(final / "replay_buffer.pkl", "rb") as file:
        assert pickle.load(file).size() == 400

    # A larger budget extends the finished run from its final checkpoint
    result = run_compare(out, data_dir, *[("600" if a == "400" else a) for a in args])
    assert_ok(result)
    assert "extending" in result.stdout and "resuming at 400/600 steps" in result.stdout
    data = read_result(result_file)
    assert [point["timesteps"] for point in data["curve"]] == [200, 400, 600]
    assert data["resumed_from"] == [saved, 400] and data["run"]["timesteps"] == 600
    # the entry's learning rate is constant: an extension is as one run of the larger budget, and says so
    assert data["extension"]["budgets"] == [400, 600] and data["extension"]["schedules"] == {}
    assert "as one run of 600 steps" in data["extension"]["note"]
    assert "(extended)" not in (out / "table.md").read_text()


def test_an_extended_run_with_a_schedule_says_it_is_not_one_run_of_its_budget(tmp_path, data_dir):
    """A linear learning-rate schedule runs over each budget in turn: after the extension the rate jumps back up
    to ``1 - steps / new budget`` of its start, so the run is marked as an extension, in its file and the table."""
    from stable_baselines3.common.save_util import load_from_zip_file

    from benchmarks.runner import checkpoint as ckpt

    out = tmp_path / "scheduled"
    args = [
        "--envs",
        "Pendulum-v1",
        "--algos",
        "intsac-d9",
        "--seeds",
        "1",
        "--workers",
        "1",
        "--timesteps",
        "300",
        "--eval-freq",
        "150",
        "--eval-episodes",
        "1",
        "--checkpoint-every",
        "100",
        "--params",
        "learning_rate=lin_0.001",
        "learning_starts=50",
    ]
    assert_ok(run_compare(out, data_dir, *args))
    result_file = result_path(out, "Pendulum-v1", "intsac-d9", 0)
    assert read_result(result_file)["extension"] is None
    result = run_compare(out, data_dir, *[("600" if a == "300" else a) for a in args])
    assert_ok(result)
    assert "extending" in result.stdout and "not one run of 600 steps" in result.stdout
    data = read_result(result_file)
    assert data["extension"]["budgets"] == [300, 600]
    assert data["extension"]["schedules"] == {"learning_rate": "lin_0.001"}
    assert "(extended)" in (out / "table.md").read_text()
    # what the note says: at step 400 the rate is that of 1 - 400/600 of the start (the last leg's schedule), where
    # the first leg ended near 0 (1 - 300/300)
    run_dir = ckpt.run_checkpoint_dir(
        tmp_path / "scheduled-checkpoints", checkpoint_spec(compare.make_runs(compare.parse_args(args))[0])
    )
    (checkpoint,) = [c for c in ckpt.checkpoints(run_dir) if c.name == "step_500"] or [None]
    assert checkpoint is not None
    model_data, params, _ = load_from_zip_file(checkpoint / "model.zip")
    rate = params["actor.optimizer"]["param_groups"][0]["lr"]
    assert rate == pytest.approx(0.001 * (1 - 499 / 600), rel=0.02)


def test_a_normalizing_run_of_integer_actions_resumes_with_its_statistics(tmp_path, powergym_data_env):
    """The run's VecNormalize sits under the integer-action wrapper; a resumed run goes on with its statistics."""
    from benchmarks.runner import checkpoint as ckpt

    out = tmp_path / "normalized"
    args = [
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
        *TINY,
        "--checkpoint-every",
        "100",
        "--params",
        "normalize=True",
    ]
    assert_ok(run_compare(out, powergym_data_env, *args))
    run_dir = ckpt.run_checkpoint_dir(
        tmp_path / "normalized-checkpoints", checkpoint_spec(compare.make_runs(compare.parse_args(args))[0])
    )

    def observations_counted() -> float:
        with open(ckpt.checkpoints(run_dir)[0] / "vecnormalize.pkl", "rb") as file:
            return pickle.load(file).obs_rms.count

    assert 200 <= observations_counted() < 215  # one per step, and one per reset (24-step episodes)
    result = run_compare(out, powergym_data_env, *[("300" if a == "200" else a) for a in args])  # extended: resumed at 200
    assert_ok(result)
    resumed = re.search(r"resuming at (\d+)/300 steps", result.stdout)
    assert resumed and 200 <= int(resumed.group(1)) < 210  # the entry's train_freq may end the run a few steps late
    assert 300 <= observations_counted() < 325  # went on from the checkpoint's, not from 0


def test_a_result_or_checkpoint_of_another_yaml_entry_is_not_taken_for_this_run(tmp_path, data_dir):
    """After an edit to hyperparams/*.yml a finished run is not counted as done, nor its checkpoint resumed."""
    from benchmarks.runner import checkpoint as ckpt

    out = tmp_path / "entry"
    args = [
        "--envs",
        "Pendulum-v1",
        "--algos",
        "intsac-d9",
        "--seeds",
        "1",
        "--workers",
        "1",
        *TINY,
        "--checkpoint-every",
        "100",
    ]
    assert_ok(run_compare(out, data_dir, *args))
    run = compare.make_runs(compare.parse_args(args))[0]
    result_file = result_path(out, "Pendulum-v1", "intsac-d9", 0)
    data = read_result(result_file)
    entry = entry_hyperparams(run)
    assert data["hyperparams"] == entry and entry["learning_rate"] == 0.001  # what the run recorded, read again
    # The run as if it had been made when the entry said another learning rate
    write_atomic(result_file, {**data, "hyperparams": {**entry, "learning_rate": 0.5}})
    result = run_compare(out, data_dir, *args)
    assert result.returncode == 2 and "made with another YAML entry" in result.stderr
    assert "learning_rate 0.5 (now 0.001)" in result.stderr
    # Its checkpoint: not resumed, the run fails and says why (the checkpoints are kept)
    result_file.unlink()
    run_dir = ckpt.run_checkpoint_dir(tmp_path / "entry-checkpoints", checkpoint_spec(run))
    state_file = ckpt.checkpoints(run_dir)[0] / ckpt.STATE_FILE
    state = json.loads(state_file.read_text())
    assert state["hyperparams"] == entry
    state_file.write_text(json.dumps({**state, "hyperparams": {**entry, "learning_rate": 0.5}}))
    result = run_compare(out, data_dir, *args)
    assert result.returncode != 0 and "FAILED: EntryChanged" in result.stdout
    assert "learning_rate 0.5 (now 0.001)" in result.stdout and not result_file.exists() and state_file.exists()


@pytest.mark.parametrize(
    "algo, resumed_from, trained",
    [
        ("intsac-d9", [], 600),  # from step 0
        ("intsac-d9", [200, 400], 200),  # its last leg resumed at 400
        ("intsac-d9", [600], 0),  # finished in its checkpoint, only the result file was missing
        ("random", [], 0),  # a baseline trains nothing
    ],
)
def test_progress_counts_the_steps_a_run_trains_in_this_process(algo, resumed_from, trained):
    args = ["--envs", "Pendulum-v1", "--algos", algo, "--seeds", "1", "--timesteps", "600"]
    run = compare.make_runs(compare.parse_args(args))[0]
    assert steps_trained_here(run, dict(resumed_from=resumed_from)) == trained
    assert steps_trained_here(run) == (0 if algo == "random" else 600)  # still to do: all of its budget


HOLD = """
import sys
from pathlib import Path
from benchmarks.runner.checkpoint import claim
with claim(Path(sys.argv[1])):
    print("held", flush=True)
    sys.stdin.read()
"""


def test_a_run_being_trained_is_left_to_its_process(tmp_path, data_dir):
    """Two runners on one checkpoint folder never train the same run side by side; a killed holder frees it."""
    from benchmarks.runner import checkpoint as ckpt

    out = tmp_path / "busy"
    args = ["--envs", "Pendulum-v1", "--algos", "random", "intsac-d9", "--seeds", "1", "--workers", "1", *TINY]
    [run] = [run for run in compare.make_runs(compare.parse_args(args)) if run.algo == "intsac-d9"]
    run_dir = ckpt.run_checkpoint_dir(tmp_path / "busy-checkpoints", checkpoint_spec(run))
    holder = subprocess.Popen(
        [sys.executable, "-c", HOLD, str(run_dir)], cwd=REPO, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True
    )
    try:
        assert holder.stdout.readline().strip() == "held"
        with pytest.raises(ckpt.RunInProgress, match=f"pid {holder.pid}"):
            with ckpt.claim(run_dir):
                pass
        result = run_compare(out, data_dir, *args)
        assert_ok(result)  # neither done nor failed: left to the holder
        assert f"skipped: another process (pid {holder.pid}) is training this run" in result.stdout
        assert "1 runs left to the other processes" in result.stdout
        assert not result_path(out, "Pendulum-v1", "intsac-d9", 0).exists()
        assert not ckpt.checkpoints(run_dir)
    finally:
        holder.kill()  # a SIGKILL: the kernel releases its lock
        holder.wait()
    result = run_compare(out, data_dir, *args)
    assert_ok(result)
    assert read_result(result_path(out, "Pendulum-v1", "intsac-d9", 0))["curve"][-1]["timesteps"] == 200


def test_a_run_finished_meanwhile_by_another_runner_keeps_its_result(tmp_path, monkeypatch, capsys):
    """Two runners on one folder: the one that gets to a run after the other finished it does not overwrite it."""
    out = tmp_path / "shared"
    args = compare.parse_args(
        [
            "--envs",
            "Pendulum-v1",
            "--algos",
            "random",
            "--seeds",
            "2",
            "--workers",
            "1",
            *TINY,
            "--out",
            str(out),
            "--checkpoint-every",
            "0",
        ]
    )

    def other_runner_first(todo, workers):
        for run in todo:
            output = run_one(run)
            if run.seed == 1:  # the other runner writes this run's result while this one evaluates it too
                finish(run, output, out, ["the other runner"])
            yield run, output, None

    monkeypatch.setattr(compare, "execute_local", other_runner_first)
    assert compare.sweep(args, ["this runner"]) == 0
    assert "random seed 1: finished meanwhile by another process; its result is kept" in capsys.readouterr().out
    assert read_result(result_path(out, "Pendulum-v1", "random", 1))["command"] == ["the other runner"]
    assert read_result(result_path(out, "Pendulum-v1", "random", 0))["command"] == ["this runner"]


@pytest.mark.slow
def test_ray_local_instance(tmp_path, data_dir):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    result = run_compare(
        out,
        data_dir,
        "--envs",
        "Pendulum-v1",
        "--algos",
        "intsac-d9",
        "random",
        "--seeds",
        "1",
        "--update-to-data",
        "0.5",
        "--ray-address",
        "local",
        "--workers",
        "2",
        *TINY,
    )
    assert_ok(result)
    assert "on Ray (local)" in result.stdout and "[2/2]" in result.stdout
    trained = read_result(result_path(out, "Pendulum-v1", "intsac-d9", 0))
    # the ratio reached the model: train every 2 steps, one gradient step
    assert trained["hyperparams"]["train_freq"] == 2 and trained["hyperparams"]["gradient_steps"] == 1
    assert trained["hyperparams"]["update_to_data"] == 0.5 and trained["hyperparams"]["entry_update_to_data"] == 1
    assert read_result(result_path(out, "Pendulum-v1", "random", 0))["curve"][0]["timesteps"] == 0
    rows = {row["algorithm"]: row for row in report.parse_table((out / "table.md").read_text())}
    assert rows["intsac-d9"]["UTD"] == "0.5 (entry 1)"


# ---------------------------------------------------------------------------------------------------------------
# Pieces, without training


@pytest.mark.parametrize(
    "args, message",
    [
        (["--envs", "PowerGym-13Bus-v0", "--algos", "sac"], "needs a Box action space"),
        (["--envs", "Pendulum-v1", "--algos", "dss"], "for PowerGym envs"),
        (["--envs", "Pendulum-v1", "--algos", "oracle"], r"'oracle' \(the upper reference\) is for PowerGym envs"),
        (["--envs", "PowerGym-13Bus-v0", "--algos", "intsac-d9"], "discretizes a Box action space"),
        (["--envs", "CartPole-v1"], "give --algos"),
        (["--envs", "NoSuchEnv-v0", "--algos", "intsac"], "unknown environment"),
        (["--envs", "Pendulum-v1", "--algos", "ppo", "--params", "tau=0.01"], "--params for ppo: key 'tau'"),
        (["--envs", "Pendulum-v1", "--algos", "intsac", "--params", "batch_size=0"], "key 'batch_size': invalid"),
        (["--envs", "Pendulum-v1", "--algos", "sac", "--first-seed", "-1"], "--first-seed must be at least 0"),
    ],
)
def test_runs_that_cannot_work_are_refused_up_front(tmp_path, args, message, request):
    if any(arg.startswith("PowerGym-") for arg in args):
        request.getfixturevalue("powergym_data_env")  # the runner builds the env to read its action space
    with pytest.raises(ValueError, match=message):
        compare.make_runs(compare.parse_args(["--out", str(tmp_path), *args]))


def test_params_override_the_entry_and_keep_variants_apart(tmp_path, data_dir):
    out = tmp_path / "params"
    args = ["--envs", "Pendulum-v1", "--algos", "intsac-d9", "random", "--seeds", "1", "--workers", "1", *TINY]
    assert_ok(run_compare(out, data_dir, *args, "--params", "ent_coef='auto_0.01'", "batch_size=32"))
    data = read_result(result_path(out, "Pendulum-v1", "intsac-d9", 0))
    assert data["run"]["params"] == {"ent_coef": "auto_0.01", "batch_size": 32}
    assert data["hyperparams"]["ent_coef"] == "auto_0.01" and data["hyperparams"]["batch_size"] == 32
    assert read_result(result_path(out, "Pendulum-v1", "random", 0))["run"]["params"] == {}  # baselines take none
    # the same folder without the overrides: another specification, refused (a variant has its own folder)
    result = run_compare(out, data_dir, *args)
    assert result.returncode == 2 and "finished runs were made with other settings" in result.stderr
    assert "params {'ent_coef': 'auto_0.01', 'batch_size': 32} (asked None)" in result.stderr
    # a result without overrides (or one written before --params existed) has the specification it had
    assert "params" not in spec_key(read_result(result_path(out, "Pendulum-v1", "random", 0))["run"])


def test_an_entry_file_replaces_the_yaml_entry_and_is_part_of_the_run(tmp_path, data_dir):
    """``--entry``: the learner's entry from a file (as benchmarks.tune writes one per trial), not from
    hyperparams/<algo>.yml: keys the YAML entry has and the file lacks do not leak in."""
    entry_file = tmp_path / "trial.yml"  # the YAML entry has learning_rate 1e-3; this one leaves it at SB3's
    entry_file.write_text("Pendulum-v1:\n  n_timesteps: 20000\n  policy: MlpPolicy\n  batch_size: 32\n")
    out = tmp_path / "entry"
    args = ["--envs", "Pendulum-v1", "--algos", "intsac-d9", "random", "--seeds", "1", "--workers", "1", *TINY]
    assert_ok(run_compare(out, data_dir, *args, "--entry", str(entry_file), "--params", "gamma=0.9"))
    data = read_result(result_path(out, "Pendulum-v1", "intsac-d9", 0))
    assert data["run"]["entry"] == {"n_timesteps": 20000, "policy": "MlpPolicy", "batch_size": 32}
    assert data["hyperparams"]["batch_size"] == 32 and data["hyperparams"]["gamma"] == 0.9  # --params on top
    assert "learning_rate" not in data["hyperparams"]
    assert "entry" not in spec_key(read_result(result_path(out, "Pendulum-v1", "random", 0))["run"])
    # the same folder with the YAML entry: another specification, refused
    result = run_compare(out, data_dir, *args, "--params", "gamma=0.9")
    assert result.returncode == 2 and "finished runs were made with other settings" in result.stderr


@pytest.mark.parametrize(
    "text, algos, message",
    [
        ("HopperBulletEnv-v0:\n  policy: MlpPolicy\n", ["intsac-d9"], "has no entry for Pendulum-v1"),
        ("- policy\n", ["intsac-d9"], "not a YAML mapping of env ids to entries"),
        ("Pendulum-v1: [\n", ["intsac-d9"], "cannot read it"),
        ("Pendulum-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\n  batch_sise: 32\n", ["intsac-d9"], "batch_sise"),
        ("Pendulum-v1:\n  policy: MlpPolicy\n", ["intsac-d9"], "'n_timesteps': missing"),
        ("Pendulum-v1:\n  policy: MlpPolicy\n", ["intsac-d9", "sac"], "one learning algorithm"),
        ("Pendulum-v1:\n  policy: MlpPolicy\n", ["random"], "one learning algorithm; the sweep has none"),
    ],
    ids=["env-missing", "not-a-mapping", "not-yaml", "unknown-key", "no-budget", "two-learners", "no-learner"],
)
def test_a_bad_entry_file_is_refused_before_anything_runs(tmp_path, text, algos, message):
    entry_file = tmp_path / "trial.yml"
    entry_file.write_text(text)
    args = compare.parse_args(["--envs", "Pendulum-v1", "--algos", *algos, "--entry", str(entry_file), *TINY])
    with pytest.raises(ValueError, match=message):
        compare.make_runs(args)


@pytest.mark.parametrize(
    "algo",
    [
        "sac-d9",
        "intsac-d1",
        "td3",
        "intsac-9",
        "sac-gr8",
        "ppo-d9-gr2",
        "intsac-gr0",
        "intsac-gr8-d17",
        "dqn-d9",
        "dqn-gr2",
        "sac-cat",
        "ppo-ord",
        "dqn-cat",
        "intsac-cat-d9",
        "intsac-cat-ord",
        "intsac-categorical",
    ],
)
def test_unknown_algorithms_are_refused(algo, capsys):
    with pytest.raises(SystemExit):
        compare.parse_args(["--algos", algo])
    assert "--algos" in capsys.readouterr().err


@pytest.mark.parametrize(
    "name, expected",
    [
        ("intsac", ("intsac", None, None, None, False)),
        ("intsac-d17", ("intsac", 17, None, None, False)),
        ("intsac-gr8", ("intsac", None, 8, None, False)),
        ("intsac-d17-gr8", ("intsac", 17, 8, None, False)),
        ("ppo-d9", ("ppo", 9, None, None, False)),
        ("dss", (None, None, None, None, False)),
        ("dqn", ("dqn", None, None, None, False)),
        ("intsac-cat", ("intsac", None, None, True, False)),
        ("inttqc-d9-gr2-ord", ("inttqc", 9, 2, False, False)),
        ("intsac-catx", ("intsac", None, None, True, True)),
        ("inttqc-d9-catx", ("inttqc", 9, None, True, True)),
    ],
)
def test_algorithm_names(name, expected):
    assert tuple(parse_algo(name)) == expected


@pytest.mark.parametrize(
    "env_id, gumbel_rao_samples, n_bins",
    [
        ("Pendulum-v1", None, 5),
        ("Pendulum-v1", 3, 5),
        ("Pendulum-v1", 3, None),
        ("PowerGym-13Bus-v0", 3, None),  # no grid, and policy_kwargs as a string (the override below)
    ],
)
def test_gumbel_rao_samples_reach_the_policy(tmp_path, request, env_id, gumbel_rao_samples, n_bins):
    """The benchmark's -gr<R> setting is in the model rl_zoo3 builds, next to the grid and the entry's
    policy_kwargs, and in the record."""
    import gymnasium as gym

    zoo.register_algorithm()
    if env_id.startswith("PowerGym-"):
        request.getfixturevalue("powergym_data_env")
        zoo.import_env_packages()
    args = argparse.Namespace(algo="intsac", env=env_id, seed=0, n_bins=n_bins)
    overrides = {} if env_id == "Pendulum-v1" else {"policy_kwargs": "dict(net_arch=[32, 32])"}
    manager = BenchmarkExperimentManager(
        args,
        "intsac",
        env_id,
        str(tmp_path),
        n_timesteps=10,
        seed=0,
        hyperparams=overrides,
        verbose=0,
        gumbel_rao_samples=gumbel_rao_samples,
    )
    with contextlib.redirect_stdout(io.StringIO()):
        model, saved_hyperparams = manager.setup_experiment()
    assert model.actor.action_dist.gumbel_rao_samples == (gumbel_rao_samples or 1)
    if env_id == "Pendulum-v1":
        assert model.actor.nvec.tolist() == [n_bins or 17]  # the YAML entry has no grid: the launcher's default
    else:
        assert model.actor.nvec.tolist() == gym.make(env_id).action_space.nvec.tolist()
        assert model.policy_kwargs["net_arch"] == [32, 32]  # the entry's, kept beside the benchmark's setting
    assert manager.record.get("gumbel_rao_samples") == gumbel_rao_samples
    assert ("gumbel_rao_samples" in str(saved_hyperparams.get("policy_kwargs"))) == (gumbel_rao_samples is not None)


def test_gumbel_rao_is_refused_for_other_algorithms(tmp_path):
    args = argparse.Namespace(algo="sac", env="Pendulum-v1", seed=0, n_bins=None)
    with pytest.raises(ValueError, match="setting of the integer algorithms"):
        BenchmarkExperimentManager(args, "sac", "Pendulum-v1", str(tmp_path), gumbel_rao_samples=8)


@pytest.mark.parametrize(
    "algo, categorical", [("intsac-cat", True), ("intsac-ord", False), ("intsac", None), ("intsac-catx", True)]
)
def test_critic_input_suffix_reaches_the_model(tmp_path, algo, categorical):
    """``-cat`` / ``-ord`` are the launcher's --categorical all / none; without it, Discrete's default
    (categorical); ``-catx`` is ``-cat`` with the expectation step."""
    zoo.register_algorithm()
    parsed = parse_algo(algo)
    args = argparse.Namespace(algo="intsac", env="CartPole-v1", seed=0, n_bins=None, categorical=parsed.categorical)
    manager = BenchmarkExperimentManager(
        args,
        "intsac",
        "CartPole-v1",
        str(tmp_path),
        n_timesteps=10,
        seed=0,
        hyperparams={"policy_kwargs": "dict(net_arch=[8])"},
        verbose=0,
        categorical_expectation=parsed.categorical_expectation,
    )
    with contextlib.redirect_stdout(io.StringIO()):
        model, saved_hyperparams = manager.setup_experiment()
    assert tuple(model.policy.categorical) == (() if categorical is False else (0,))
    assert saved_hyperparams.get("categorical") == categorical
    expectation = algo.endswith("-catx")
    assert model.policy.categorical_expectation == expectation
    assert getattr(model.critic, "action_encoder", None) is None or model.critic.action_encoder.expectation == expectation
    assert manager.record.get("categorical_expectation", False) == expectation


def test_dqn_needs_a_discrete_action_space():
    with pytest.raises(ValueError, match="'dqn'.*needs a Discrete action space; Pendulum-v1"):
        compare.make_runs(compare.parse_args(["--envs", "Pendulum-v1", "--algos", "dqn", *TINY]))


@pytest.mark.parametrize("env_id", ["PowerGym-13Bus-v0", "PowerGym-8500Node-v0"])
def test_eval_days_validation_trains_on_fit_days_and_evaluates_on_validation_days(tmp_path, powergym_data_env, env_id):
    from sb3_intsac.envs.powergym.env import profile_split

    args = ["--preset", "powergym", "--envs", env_id, "--algos", "intsac", "--seeds", "1", "--out", str(tmp_path)]
    (test_run,) = compare.make_runs(compare.parse_args(args))
    (run,) = compare.make_runs(compare.parse_args([*args, "--eval-days", "validation"]))
    substitute = {"substitute_load_shape": True} if env_id == "PowerGym-8500Node-v0" else {}
    assert test_run.env_kwargs == substitute and test_run.eval_env_kwargs == {**substitute, "load_profiles": "test"}
    assert run.env_kwargs == {**substitute, "load_profiles": "fit"}
    assert run.eval_env_kwargs == {**substitute, "load_profiles": "validation"}
    assert checkpoint_spec(run) != checkpoint_spec(test_run)  # never resumed or taken for the other
    if env_id != "PowerGym-13Bus-v0":
        return
    # the envs the run trains and evaluates on (rl_zoo3's, built from the run) draw from those days
    manager = experiment_manager(run, str(tmp_path / "logs"))
    manager.setup_experiment()
    env, eval_env = manager.create_envs(1, no_log=True), manager.create_envs(1, eval_env=True)
    n = env.get_attr("num_profiles")[0]
    assert list(env.get_attr("profile_pool")[0]) == list(profile_split(n, "fit"))
    assert list(eval_env.get_attr("profile_pool")[0]) == list(profile_split(n, "validation"))
    assert not set(profile_split(n, "validation")) & set(profile_split(n, "test"))
    env.close()
    eval_env.close()


def test_eval_days_are_refused_where_they_cannot_hold(tmp_path, capsys):
    with pytest.raises(ValueError, match="--eval-days validation needs the load-profile splits"):
        compare.make_runs(
            compare.parse_args(
                ["--envs", "Pendulum-v1", "--algos", "sac", "--eval-days", "validation", "--out", str(tmp_path)]
            )
        )
    with pytest.raises(SystemExit) as exit_info:  # the days of one env setting for both envs: refused
        compare.parse_args(["--envs", "PowerGym-13Bus-v0", "--env-kwargs", "load_profiles='fit'"])
    assert exit_info.value.code == 2 and "load_profiles is set by --eval-days" in capsys.readouterr().err


def test_presets_and_overrides(tmp_path, powergym_data_env):
    runs = compare.make_runs(
        compare.parse_args(
            ["--preset", "powergym", "--envs", "PowerGym-8500Node-v0", "--seeds", "2", "--update-to-data", "0.25"]
        )
    )
    assert [(r.algo, r.seed) for r in runs] == [(a, s) for a in ("intsac", "ppo", "random", "dss") for s in (0, 1)]
    assert all(r.env_kwargs == {"substitute_load_shape": True} for r in runs)
    assert all(r.eval_env_kwargs["load_profiles"] == "test" for r in runs)
    assert [r.update_to_data for r in runs if r.seed == 0] == [0.25, None, None, None]
    rao = compare.make_runs(compare.parse_args(["--preset", "gumbel-rao"]))
    assert {(r.env, r.algo) for r in rao} == {
        ("Pendulum-v1", "intsac-d17"),
        ("Pendulum-v1", "intsac-d17-gr8"),
        ("PowerGym-13Bus-v0", "intsac"),
        ("PowerGym-13Bus-v0", "intsac-gr8"),
    }
    bullet = compare.make_runs(compare.parse_args(["--preset", "bullet", "--envs", "ReacherBulletEnv-v0"]))
    assert {r.algo for r in bullet} == {"sac", "intsac-d9", "intsac-d17"} and len(bullet) == 9
    assert {(r.timesteps, r.eval_freq) for r in bullet} == {(1_000_000, 10_000)}
    later = compare.make_runs(
        compare.parse_args(
            ["--preset", "bullet", "--envs", "ReacherBulletEnv-v0", "--algos", "sac", "--seeds", "2", "--first-seed", "3"]
        )
    )
    assert [r.seed for r in later] == [3, 4]
    assert later[0] == next(
        r
        for r in compare.make_runs(
            compare.parse_args(["--preset", "bullet", "--envs", "ReacherBulletEnv-v0", "--algos", "sac", "--seeds", "5"])
        )
        if r.seed == 3
    )


@pytest.mark.parametrize(
    "train_freq, ratio, expected",
    [(8, 0.25, (8, 2)), (8, 1, (8, 8)), (1, 1, (1, 1)), (1, 0.25, (4, 1)), (1, 2, (1, 2)), (3, 0.5, (2, 1))],
)
def test_update_to_data_schedule(train_freq, ratio, expected):
    assert scaled_update_schedule(train_freq, 1, ratio) == expected
    new_train_freq, gradient_steps = expected
    assert gradient_steps / new_train_freq == pytest.approx(ratio)


def test_update_to_data_needs_steps():
    with pytest.raises(ValueError, match="in steps"):
        scaled_update_schedule([1, "episode"], 1, 0.5)


@pytest.mark.parametrize("progress_s, lines", [(0.0, 2 * 200), (float("inf"), 0)])
def test_a_baselines_evaluation_says_where_it_is(monkeypatch, capsys, progress_s, lines):
    """A baseline's evaluation (the oracle's takes hours on 8500Node) prints its episode and step as it goes."""
    from benchmarks.runner import train

    monkeypatch.setattr(train, "PROGRESS_S", progress_s)
    (run,) = compare.make_runs(
        compare.parse_args(["--envs", "Pendulum-v1", "--algos", "random", "--seeds", "1", "--eval-episodes", "2"])
    )
    result = run_one(run)
    said = re.findall(r"random seed 0: episode (\d)/2, step (\d+) \(\d+ s\)", capsys.readouterr().out)
    assert len(said) == lines
    if lines:  # every step of both episodes, in order (Pendulum's episodes are 200 steps)
        assert said == [(str(episode), str(step)) for episode in (1, 2) for step in range(1, 201)]
    assert len(result["curve"][0]["returns"]) == 2

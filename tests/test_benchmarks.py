"""The benchmark runner and report (``benchmarks.compare``, ``benchmarks.report``), with tiny budgets.

The sweeps run as subprocesses, as a user runs them: the quick preset end to end (runs, skips finished runs,
report, table read back), a runner killed mid-sweep and resumed, corrupt and half-written result files redone,
and the Ray path on a local Ray instance.
"""

import argparse
import contextlib
import csv
import io
import json
import os
import pickle
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
import yaml
from conftest import fake_result

from benchmarks import compare, report
from benchmarks.runner import statistics, tables
from benchmarks.runner.algos import parse_algo
from benchmarks.runner.bookkeeping import finish, steps_trained_here
from benchmarks.runner.results import FORMAT, InvalidResult, read_result, result_path, write_atomic
from benchmarks.runner.spec import checkpoint_spec, entry_hyperparams, spec_key
from benchmarks.runner.train import run_one
from benchmarks.runner.zoo import BenchmarkExperimentManager, experiment_manager, scaled_update_schedule
from sb3_intsac import samplers, zoo

REPO = Path(__file__).resolve().parent.parent
TINY = ["--timesteps", "200", "--eval-freq", "100", "--eval-episodes", "2"]
TIMEOUT = 300


def compare_command(out: Path, *args: str) -> list[str]:
    """The runner's command line; the checkpoints go beside ``out`` (never into the user's cache)."""
    checkpoints = out.parent / f"{out.name}-checkpoints"
    return [sys.executable, "-m", "benchmarks.compare", "--out", str(out), "--checkpoint-dir", str(checkpoints), *args]


def run_compare(out: Path, data_dir: Path, *args: str) -> subprocess.CompletedProcess:
    result = subprocess.run(compare_command(out, *args), cwd=REPO, env=environment(data_dir), capture_output=True,
                            text=True, timeout=TIMEOUT)
    return result


def environment(data_dir: Path) -> dict[str, str]:
    return {**os.environ, "PYTHONUNBUFFERED": "1", "SB3_INTSAC_POWERGYM_DATA": str(data_dir)}


def assert_ok(result: subprocess.CompletedProcess) -> None:
    assert result.returncode == 0, f"exit {result.returncode}\n{result.stdout[-4000:]}\n{result.stderr[-4000:]}"


def expected_files(out: Path, envs_algos: dict[str, list[str]], seeds: int) -> list[Path]:
    return [result_path(out, env, algo, seed) for env, algos in envs_algos.items() for algo in algos
            for seed in range(seeds)]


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
    for changed, difference in ((["--timesteps", "100", "--eval-freq", "100"], "timesteps 200 (asked 100)"),
                                (["--timesteps", "200", "--eval-freq", "50"], "eval_freq 100 (asked 50)")):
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
        result = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True,
                                timeout=TIMEOUT)
        assert result.returncode == 2, result.stderr
        assert f"argument {option}" in result.stderr and str(target) in result.stderr
        assert "runs in" not in result.stdout  # nothing started
    if target.is_dir():
        target.chmod(0o700)


def test_resume_after_killing_the_runner(tmp_path, data_dir):
    out = tmp_path / "killed"
    args = ("--envs", "Pendulum-v1", "--algos", "intsac-d9", "--seeds", "3", "--workers", "1", *TINY)
    runner = subprocess.Popen(compare_command(out, *args), cwd=REPO, env=environment(data_dir),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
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
    args = ("--envs", "Pendulum-v1", "--algos", "intsac-d9", "--seeds", "1", "--workers", "1",
            "--timesteps", "100000", "--eval-freq", "100000", "--checkpoint-every", "0")
    runner = subprocess.Popen(compare_command(out, *args), cwd=REPO, env=environment(data_dir),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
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
    args = ["--envs", "Pendulum-v1", "--algos", "intsac-d9", "--seeds", "2", "--workers", "1", "--timesteps",
            "100000", "--eval-freq", "200", "--eval-episodes", "1", "--checkpoint-every", "100000"]
    runner = subprocess.Popen(compare_command(out, *args), cwd=REPO, env=environment(data_dir), text=True,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, start_new_session=True)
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
    args = ["--envs", "Pendulum-v1", "--algos", "intsac-d9", "--seeds", "1", "--workers", "1", "--timesteps", "400",
            "--eval-freq", "200", "--eval-episodes", "2", "--checkpoint-every", "200"]
    spec = checkpoint_spec(compare.make_runs(compare.parse_args(args))[0])
    run_dir = ckpt.run_checkpoint_dir(tmp_path / "killed-checkpoints", spec)
    runner = subprocess.Popen(compare_command(out, *args), cwd=REPO, env=environment(data_dir),
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, start_new_session=True)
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
    args = ["--envs", "Pendulum-v1", "--algos", "intsac-d9", "--seeds", "1", "--workers", "1", "--timesteps", "300",
            "--eval-freq", "150", "--eval-episodes", "1", "--checkpoint-every", "100",
            "--params", "learning_rate=lin_0.001", "learning_starts=50"]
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
    run_dir = ckpt.run_checkpoint_dir(tmp_path / "scheduled-checkpoints",
                                             checkpoint_spec(compare.make_runs(compare.parse_args(args))[0]))
    (checkpoint,) = [c for c in ckpt.checkpoints(run_dir) if c.name == "step_500"] or [None]
    assert checkpoint is not None
    model_data, params, _ = load_from_zip_file(checkpoint / "model.zip")
    rate = params["actor.optimizer"]["param_groups"][0]["lr"]
    assert rate == pytest.approx(0.001 * (1 - 499 / 600), rel=0.02)


def test_a_normalizing_run_of_integer_actions_resumes_with_its_statistics(tmp_path, powergym_data_env):
    """The run's VecNormalize sits under the integer-action wrapper; a resumed run goes on with its statistics."""
    from benchmarks.runner import checkpoint as ckpt

    out = tmp_path / "normalized"
    args = ["--preset", "powergym", "--envs", "PowerGym-13Bus-v0", "--algos", "intsac", "--seeds", "1",
            "--workers", "1", *TINY, "--checkpoint-every", "100", "--params", "normalize=True"]
    assert_ok(run_compare(out, powergym_data_env, *args))
    run_dir = ckpt.run_checkpoint_dir(tmp_path / "normalized-checkpoints",
                                             checkpoint_spec(compare.make_runs(compare.parse_args(args))[0]))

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
    args = ["--envs", "Pendulum-v1", "--algos", "intsac-d9", "--seeds", "1", "--workers", "1", *TINY,
            "--checkpoint-every", "100"]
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


@pytest.mark.parametrize("algo, resumed_from, trained", [
    ("intsac-d9", [], 600),  # from step 0
    ("intsac-d9", [200, 400], 200),  # its last leg resumed at 400
    ("intsac-d9", [600], 0),  # finished in its checkpoint, only the result file was missing
    ("random", [], 0),  # a baseline trains nothing
])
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
    holder = subprocess.Popen([sys.executable, "-c", HOLD, str(run_dir)], cwd=REPO, stdin=subprocess.PIPE,
                              stdout=subprocess.PIPE, text=True)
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
    args = compare.parse_args(["--envs", "Pendulum-v1", "--algos", "random", "--seeds", "2", "--workers", "1",
                               *TINY, "--out", str(out), "--checkpoint-every", "0"])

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


def test_a_corrupt_checkpoint_falls_back_to_the_one_before(tmp_path):
    from stable_baselines3.common.env_util import make_vec_env

    from benchmarks.runner import checkpoint as ckpt
    from sb3_intsac import Discretize, IntegerSAC

    env = make_vec_env("Pendulum-v1", n_envs=1, seed=0, wrapper_class=Discretize, wrapper_kwargs=dict(n_bins=5))
    eval_env = make_vec_env("Pendulum-v1", n_envs=1, seed=1, wrapper_class=Discretize, wrapper_kwargs=dict(n_bins=5))
    model = IntegerSAC("MlpPolicy", env, learning_starts=10, policy_kwargs=dict(net_arch=[16]), seed=0)
    run = dict(env="Pendulum-v1", algo="intsac-d5", seed=0, eval_freq=10, eval_episodes=1)
    run_dir = tmp_path / "run"
    for steps in (20, 40, 60):
        model.learn(20, reset_num_timesteps=False)
        ckpt.save(run_dir, model, eval_env, {**run, "timesteps": 100}, [dict(timesteps=steps)], [], 1.0, {}, [100])
    assert [p.name for p in ckpt.checkpoints(run_dir)] == ["step_60", "step_40"]  # the two newest are kept
    (run_dir / ".step_80.half-written").mkdir()  # a checkpoint whose writer was killed is never read
    messages: list[str] = []
    found = ckpt.latest(run_dir, run, 100, log=messages.append)
    assert found is not None and found.num_timesteps == 60 and not messages

    model_file = run_dir / "step_60" / "model.zip"
    model_file.write_bytes(model_file.read_bytes()[:100])
    found = ckpt.latest(run_dir, run, 100, log=messages.append)
    assert found is not None and found.num_timesteps == 40
    assert "model.zip is corrupt" in messages[0]
    (run_dir / "step_40" / ckpt.STATE_FILE).write_text('{"files": ')
    messages.clear()
    assert ckpt.latest(run_dir, run, 100, log=messages.append) is None
    assert "no readable state.json" in messages[1] and "starts from step 0" in messages[-1]
    # Another run's checkpoint, or one past the budget, is not used either
    ckpt.save(run_dir, model, eval_env, {**run, "timesteps": 100}, [], [], 1.0, {}, [100])
    messages.clear()
    assert ckpt.latest(run_dir, {**run, "seed": 1}, 100, log=messages.append) is None
    assert "made for another run" in messages[0]
    messages.clear()
    assert ckpt.latest(run_dir, run, 50, log=messages.append) is None
    assert "past this run's budget of 50 steps" in messages[0]
    # but the final checkpoint of a run of that budget is used even past it (train_freq 9 ends 10000 at 10008)
    model.learn(5, reset_num_timesteps=False)
    ckpt.save(run_dir, model, eval_env, {**run, "timesteps": model.num_timesteps - 3}, [], [], 1.0, {},
                     [model.num_timesteps - 3])
    found = ckpt.latest(run_dir, run, model.num_timesteps - 3, log=messages.append)
    assert found is not None and found.num_timesteps == model.num_timesteps


def test_a_smaller_budget_beside_an_extended_run_keeps_its_own_checkpoints_and_clears_a_killed_write(tmp_path):
    from stable_baselines3.common.env_util import make_vec_env

    from benchmarks.runner import checkpoint as ckpt
    from sb3_intsac import Discretize, IntegerSAC

    env = make_vec_env("Pendulum-v1", n_envs=1, seed=0, wrapper_class=Discretize, wrapper_kwargs=dict(n_bins=5))
    model = IntegerSAC("MlpPolicy", env, learning_starts=10, policy_kwargs=dict(net_arch=[16]), seed=0)
    run = dict(env="Pendulum-v1", algo="intsac-d5", seed=0, eval_freq=10, eval_episodes=1, timesteps=100)
    run_dir = tmp_path / "run"
    for steps in (500, 400):  # the extended run's two checkpoints, past this run's budget
        (run_dir / f"step_{steps}").mkdir(parents=True)
    (run_dir / ".step_30.killed").mkdir()  # a writer killed mid-write
    for steps in (20, 40, 60):
        model.learn(20, reset_num_timesteps=False)
        ckpt.save(run_dir, model, env, run, [dict(timesteps=steps)], [], 1.0, {}, [100])
        assert not (run_dir / ".step_30.killed").exists()
    assert [p.name for p in ckpt.checkpoints(run_dir)] == ["step_500", "step_400", "step_60", "step_40"]
    assert not [p.name for p in run_dir.iterdir() if p.name.startswith(".")]
    found = ckpt.latest(run_dir, {k: v for k, v in run.items() if k != "timesteps"}, 100, log=print)
    assert found is not None and found.num_timesteps == 60


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX owners and modes")
def test_a_checkpoint_others_could_have_written_is_not_read(tmp_path):
    from stable_baselines3.common.env_util import make_vec_env

    from benchmarks.runner import checkpoint as ckpt
    from sb3_intsac import Discretize, IntegerSAC

    env = make_vec_env("Pendulum-v1", n_envs=1, seed=0, wrapper_class=Discretize, wrapper_kwargs=dict(n_bins=5))
    model = IntegerSAC("MlpPolicy", env, learning_starts=10, policy_kwargs=dict(net_arch=[16]), seed=0)
    spec = dict(env="Pendulum-v1", algo="intsac-d5", seed=0, eval_freq=10, eval_episodes=1)
    run_dir = ckpt.run_checkpoint_dir(tmp_path / "shared", spec)
    model.learn(20)
    folder = ckpt.save(run_dir, model, env, {**spec, "timesteps": 100}, [], [], 1.0, {}, [100])
    # created private: the run's folders 0700, its files 0600
    for path in (run_dir.parent.parent, run_dir.parent, run_dir, folder):
        assert path.stat().st_mode & 0o777 == 0o700, path
    assert {path.stat().st_mode & 0o777 for path in folder.iterdir()} == {0o600}
    assert ckpt.latest(run_dir, spec, 100, log=print) is not None

    messages: list[str] = []
    for path, mode in ((run_dir.parent, 0o777), (folder / "rng.pkl", 0o666)):
        os.chmod(path, mode)
        messages.clear()
        assert ckpt.latest(run_dir, spec, 100, log=messages.append) is None
        assert f"{path} belongs to user id {os.getuid()} with mode {oct(mode)}" in messages[0]
        assert "it is not read" in messages[0] and "starts from step 0" in messages[-1]
        os.chmod(path, 0o700 if path.is_dir() else 0o600)
    if os.getuid() == 0:  # as root a file can be given to another user
        os.chown(folder / "replay_buffer.pkl", 12345, -1)
        messages.clear()
        assert ckpt.latest(run_dir, spec, 100, log=messages.append) is None
        assert "belongs to user id 12345" in messages[0]


def critic_probe(tmp_path: Path, data_dir: Path, env_id: str, algo: str,
                 *compare_args: str) -> tuple[dict, subprocess.CompletedProcess]:
    """A tiny ``benchmarks.compare`` run of ``algo`` (seed 0), then ``benchmarks.probes.critic_probe`` on it: its numbers."""
    out = tmp_path / "runs"
    assert_ok(run_compare(out, data_dir, "--envs", env_id, "--algos", algo, "--seeds", "1", "--workers", "1",
                          *compare_args, *TINY))
    numbers = tmp_path / "probe.json"
    command = [sys.executable, "-m", "benchmarks.probes.critic_probe", "--results", str(out), "--env", env_id, "--algo", algo,
               "--seed", "0", "--checkpoint-dir", str(tmp_path / "runs-checkpoints"), "--out", str(numbers)]
    result = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True,
                            timeout=TIMEOUT)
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
    command = [sys.executable, "-m", "benchmarks.probes.quantized_policy", "--results", str(tmp_path / "runs"), "--env",
               "Pendulum-v1", "--algo", "intsac-d9", "--seed", "0", "--checkpoint-dir", str(tmp_path / "runs-checkpoints")]
    refused = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True,
                             timeout=TIMEOUT)
    assert refused.returncode == 2 and "intsac-d9 acts on an integer grid already" in refused.stderr


def test_critic_probe_sweeps_each_dimensions_integers_against_the_slope():
    import torch as th

    from benchmarks.probes.critic_probe import integer_sweep

    # Q = -(x_0 - 0.5)^2 - x_1 on the grids of n = 5 (-1, -0.5, 0, 0.5, 1) and n = 3 (-1, 0, 1): best integers 3 and 0
    def q(observations, actions):
        return -(actions[:, 0] - 0.5) ** 2 - actions[:, 1] + 0 * observations[:, 0]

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
    assert_ok(run_compare(out, data_dir, "--envs", "Pendulum-v1", "--algos", "sac", "--seeds", "1", "--workers", "1",
                          *TINY))
    numbers = tmp_path / "quantized.json"
    chosen = ["--results", str(out), "--env", "Pendulum-v1", "--seed", "0", "--checkpoint-dir",
              str(tmp_path / "runs-checkpoints")]
    command = [sys.executable, "-m", "benchmarks.probes.quantized_policy", *chosen, "--n-bins", "2", "100001",
               "--episodes", "3", "--out", str(numbers)]
    result = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True,
                            timeout=TIMEOUT)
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
    probe = subprocess.run([sys.executable, "-m", "benchmarks.probes.critic_probe", *chosen, "--algo", "sac"], cwd=REPO,
                           env=environment(data_dir), capture_output=True, text=True, timeout=TIMEOUT)
    assert probe.returncode == 2 and "sac is a continuous learner" in probe.stderr


def test_critic_probe_groups_the_buffers_episodes_by_where_they_ended():
    from benchmarks.probes.critic_probe import training_episodes

    # episodes of steps 0-1 (a fall), 2-4 (a time limit) and 5-6 (a fall); the buffer begins at env step 8
    rewards = np.array([1.0, 1.0, 2.0, 2.0, 2.0, 5.0, 5.0, 9.0])
    dones = np.array([0, 1, 0, 0, 1, 0, 1, 0])
    timeouts = np.array([0, 0, 0, 0, 1, 0, 0, 0])
    rows = training_episodes(rewards, dones, timeouts, first_step=8, window=5)
    assert [row["steps"] for row in rows] == [[5, 10], [10, 15]]
    assert rows[0] == dict(steps=[5, 10], episodes=1, mean_return=2.0, best_return=2.0, mean_length=2.0,
                           time_limits=0.0)
    assert rows[1]["episodes"] == 2 and rows[1]["mean_return"] == 8.0 and rows[1]["best_return"] == 10.0
    assert rows[1]["mean_length"] == 2.5 and rows[1]["time_limits"] == 0.5
    with pytest.raises(ValueError, match="window"):
        training_episodes(rewards, dones, timeouts, first_step=0, window=0)


@pytest.mark.parametrize("env_kwargs, hyperparams, extra, masked", [
    ({}, {}, 0, False),
    ({}, {"env_wrapper": "sb3_intsac.wrappers.FiniteHorizon"}, 1, False),  # the hour of a finite-horizon entry
    ({"max_tap_change": 2}, {}, 0, True),  # masks even where the config.yml does not list their wrapper
])
def test_the_figures_run_a_day_in_the_runs_own_env(powergym_data_env, env_kwargs, hyperparams, extra, masked):
    from benchmarks.runner.trained import evaluation_env
    from sb3_intsac import zoo
    from sb3_intsac.masks import is_masked_space

    zoo.import_env_packages()
    result = {"run": {"env": "PowerGym-13Bus-v0", "eval_env_kwargs": {"load_profiles": "test", **env_kwargs}},
              "hyperparams": hyperparams}
    env, plain = evaluation_env(result), evaluation_env({"run": result["run"]}, max_tap_change=None)
    assert is_masked_space(env.observation_space) == masked
    if not masked:
        assert env.observation_space.shape[0] == plain.observation_space.shape[0] + extra
        assert env.reset(options={"load_profile": 1})[0].shape == env.observation_space.shape
    assert evaluation_env(result, dss_control=True).unwrapped.dss_control  # the controllers' day, the same env


def test_policy_day_figure_of_a_trained_powergym_run(tmp_path, data_dir):
    # A run with the tap-rate limit: its model was trained with masks, and the day is run in the same settings
    out = tmp_path / "pg"
    assert_ok(run_compare(out, data_dir, "--preset", "powergym", "--envs", "PowerGym-13Bus-v0", "--algos", "intsac",
                          "--seeds", "1", "--workers", "1", "--env-kwargs", "max_tap_change=2", *TINY))
    figure = tmp_path / "day.png"
    command = [sys.executable, "-m", "benchmarks.probes.policy_day", "--results", str(out), "--env", "PowerGym-13Bus-v0",
               "--checkpoint-dir", str(tmp_path / "pg-checkpoints"), "--out", str(figure)]
    result = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True,
                            timeout=TIMEOUT)
    assert_ok(result)
    printed = json.loads(result.stdout.strip().splitlines()[-1])
    assert printed["day"] == 1 and printed["seed"] == 0  # the first test day (odd indices)
    assert figure.stat().st_size > 10_000
    with open(figure.with_suffix(".csv")) as file:
        rows = list(csv.DictReader(file))
    assert [(row["controller"], int(row["hour"])) for row in rows] == [
        (name, hour) for name in ("policy", "opendss") for hour in range(1, 25)]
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
    result = subprocess.run([*command[:-1], str(sampled), "--stochastic"], cwd=REPO, env=environment(data_dir),
                            capture_output=True, text=True, timeout=TIMEOUT)
    assert_ok(result)
    assert json.loads(result.stdout.strip().splitlines()[-1])["stochastic"] and sampled.stat().st_size > 10_000

    # A run without checkpoints cannot be shown, and the message says why
    command[command.index("--checkpoint-dir") + 1] = str(tmp_path / "elsewhere")
    result = subprocess.run(command, cwd=REPO, env=environment(data_dir), capture_output=True, text=True,
                            timeout=TIMEOUT)
    assert result.returncode == 2 and "no final checkpoint" in result.stderr


@pytest.mark.slow
def test_ray_local_instance(tmp_path, data_dir):
    pytest.importorskip("ray")
    out = tmp_path / "ray"
    result = run_compare(out, data_dir, "--envs", "Pendulum-v1", "--algos", "intsac-d9", "random", "--seeds", "1",
                         "--update-to-data", "0.5", "--ray-address", "local", "--workers", "2", *TINY)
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


@pytest.mark.parametrize("text, algos, message", [
    ("HopperBulletEnv-v0:\n  policy: MlpPolicy\n", ["intsac-d9"], "has no entry for Pendulum-v1"),
    ("- policy\n", ["intsac-d9"], "not a YAML mapping of env ids to entries"),
    ("Pendulum-v1: [\n", ["intsac-d9"], "cannot read it"),
    ("Pendulum-v1:\n  n_timesteps: 100\n  policy: MlpPolicy\n  batch_sise: 32\n", ["intsac-d9"], "batch_sise"),
    ("Pendulum-v1:\n  policy: MlpPolicy\n", ["intsac-d9"], "'n_timesteps': missing"),
    ("Pendulum-v1:\n  policy: MlpPolicy\n", ["intsac-d9", "sac"], "one learning algorithm"),
    ("Pendulum-v1:\n  policy: MlpPolicy\n", ["random"], "one learning algorithm; the sweep has none"),
], ids=["env-missing", "not-a-mapping", "not-yaml", "unknown-key", "no-budget", "two-learners", "no-learner"])
def test_a_bad_entry_file_is_refused_before_anything_runs(tmp_path, text, algos, message):
    entry_file = tmp_path / "trial.yml"
    entry_file.write_text(text)
    args = compare.parse_args(["--envs", "Pendulum-v1", "--algos", *algos, "--entry", str(entry_file), *TINY])
    with pytest.raises(ValueError, match=message):
        compare.make_runs(args)


@pytest.mark.parametrize("algo", ["sac-d9", "intsac-d1", "td3", "intsac-9", "sac-gr8", "ppo-d9-gr2", "intsac-gr0",
                                  "intsac-gr8-d17", "dqn-d9", "dqn-gr2", "sac-cat", "ppo-ord", "dqn-cat",
                                  "intsac-cat-d9", "intsac-cat-ord", "intsac-categorical"])
def test_unknown_algorithms_are_refused(algo, capsys):
    with pytest.raises(SystemExit):
        compare.parse_args(["--algos", algo])
    assert "--algos" in capsys.readouterr().err


@pytest.mark.parametrize(
    "name, expected",
    [("intsac", ("intsac", None, None, None)), ("intsac-d17", ("intsac", 17, None, None)),
     ("intsac-gr8", ("intsac", None, 8, None)), ("intsac-d17-gr8", ("intsac", 17, 8, None)),
     ("ppo-d9", ("ppo", 9, None, None)), ("dss", (None, None, None, None)), ("dqn", ("dqn", None, None, None)),
     ("intsac-cat", ("intsac", None, None, True)), ("inttqc-d9-gr2-ord", ("inttqc", 9, 2, False))],
)
def test_algorithm_names(name, expected):
    assert tuple(parse_algo(name)) == expected


@pytest.mark.parametrize("env_id, gumbel_rao_samples, n_bins", [
    ("Pendulum-v1", None, 5), ("Pendulum-v1", 3, 5), ("Pendulum-v1", 3, None),
    ("PowerGym-13Bus-v0", 3, None),  # no grid, and policy_kwargs as a string (the override below)
])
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
    manager = BenchmarkExperimentManager(args, "intsac", env_id, str(tmp_path), n_timesteps=10, seed=0,
                                         hyperparams=overrides, verbose=0, gumbel_rao_samples=gumbel_rao_samples)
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
        ("sac", ""), ("intsac-d17", "sac"), ("intsac-d17-gr8", "intsac-d17"), ("random", ""),
        ("intsac", ""), ("intsac-gr8", "intsac")]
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
    finals = {"intsac-cat": [4.0, 6.0], "intsac-ord": [1.0, 3.0], "ppo": [2.0, 2.0], "dqn": [3.0, 5.0],
              "intsac-gr8-cat": [6.0, 6.0]}
    for algo, values in finals.items():
        for seed, final in enumerate(values):
            fake_result(tmp_path, "CartPole-v1", algo, seed, final)
    rows = {row["algorithm"]: row for row in report.parse_table(report.write_report(tmp_path))}
    # the categorical variant against its ordinal twin, the ordinal one against PPO, a Gumbel-Rao one its STGS twin
    assert {algo: row["vs"] for algo, row in rows.items()} == {
        "intsac-cat": "intsac-ord", "intsac-ord": "ppo", "intsac-gr8-cat": "intsac-cat", "ppo": "", "dqn": ""}
    assert rows["intsac-cat"]["ratio or difference [95% CI]"].startswith("ratio 2.500")
    assert rows["intsac-ord"]["ratio or difference [95% CI]"].startswith("difference +0")
    assert tables.label("intsac-cat") == "integer SAC, categorical"
    assert tables.label("intsac-d9-ord") == "integer SAC d9, ordinal" and tables.label("dqn") == "DQN"


@pytest.mark.parametrize("algo, categorical", [("intsac-cat", True), ("intsac-ord", False), ("intsac", None)])
def test_critic_input_suffix_reaches_the_model(tmp_path, algo, categorical):
    """``-cat`` / ``-ord`` are the launcher's --categorical all / none; without it, Discrete's default
    (categorical)."""
    zoo.register_algorithm()
    parsed = parse_algo(algo)
    args = argparse.Namespace(algo="intsac", env="CartPole-v1", seed=0, n_bins=None, categorical=parsed.categorical)
    manager = BenchmarkExperimentManager(args, "intsac", "CartPole-v1", str(tmp_path), n_timesteps=10, seed=0,
                                         hyperparams={"policy_kwargs": "dict(net_arch=[8])"}, verbose=0)
    with contextlib.redirect_stdout(io.StringIO()):
        model, saved_hyperparams = manager.setup_experiment()
    assert tuple(model.policy.categorical) == (() if categorical is False else (0,))
    assert saved_hyperparams.get("categorical") == categorical


def test_dqn_needs_a_discrete_action_space():
    with pytest.raises(ValueError, match="'dqn'.*needs a Discrete action space; Pendulum-v1"):
        compare.make_runs(compare.parse_args(["--envs", "Pendulum-v1", "--algos", "dqn", *TINY]))


def test_several_folders_are_reported_as_one_and_a_run_in_two_is_refused(tmp_path):
    stgs, rao, dest = tmp_path / "stgs", tmp_path / "rao", tmp_path / "both"
    for seed, final in enumerate([1.0, 3.0]):
        fake_result(stgs, "Pendulum-v1", "intsac-d17", seed, final)
        fake_result(rao, "Pendulum-v1", "intsac-d17-gr8", seed, final + 3.0)
    rows = report.parse_table(report.write_report([stgs, rao], dest))
    # the variant written into its own folder is compared with its twin of the other folder
    assert [(row["algorithm"], row["vs"], row["seeds"]) for row in rows] == [
        ("intsac-d17", "", "2"), ("intsac-d17-gr8", "intsac-d17", "2")]
    assert rows[1]["ratio or difference [95% CI]"].startswith("ratio 2.500")
    assert (dest / "table.md").exists() and not (stgs / "table.md").exists() and not (rao / "table.md").exists()
    with pytest.raises(ValueError, match="need a destination"):
        report.write_report([stgs, rao])
    fake_result(rao, "Pendulum-v1", "intsac-d17", 1, 9.0)  # seed 1 of the twin in both folders: which one?
    with pytest.raises(ValueError, match=r"stgs/Pendulum-v1/intsac-d17/seed_1.json and .*rao/Pendulum-v1/intsac-d17/seed_1"):
        report.write_report([stgs, rao], dest)
    result = subprocess.run([sys.executable, "-m", "benchmarks.report", str(stgs), str(rao), "--dest", str(dest)],
                            cwd=REPO, capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "are the same run (Pendulum-v1 intsac-d17 seed 1)" in result.stderr


def curve_result(out: Path, env: str, algo: str, seed: int, means: list[float]) -> None:
    """A finished result file whose run evaluated ``means`` at steps 100, 200, ... (one minute apart)."""
    run = dict(env=env, algo=algo, seed=seed, timesteps=100 * len(means), eval_freq=100, eval_episodes=1)
    steps = [0] if algo in ("random", "dss", "oracle") else [100 * (k + 1) for k in range(len(means))]
    write_atomic(result_path(out, env, algo, seed), dict(
        format=FORMAT, status="done", preset="powergym", run=run, hyperparams={}, wall_time=60.0 * len(means),
        curve=[dict(timesteps=t, mean=m, std=0.0, wall=60.0 * (k + 1), returns=[m])
               for k, (t, m) in enumerate(zip(steps, means))]))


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
    estimate, low, high = (float(x) for x in rows["intsac"]["normalized score [95% CI]"].replace("[", "").replace(
        "]", "").replace(",", "").split())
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
    expected = np.mean([np.trapezoid(m, dx=100) / 300 for m in ([-30, -20, -15, -9], [-35, -30, -24, -11],
                                                                [-38, -26, -25, -12])])
    assert float(areas["intsac"]["mean return over training"].split(" ± ")[0]) == pytest.approx(expected, abs=0.01)
    assert areas["intsac"]["vs"] == "ppo" and areas["intsac"]["ratio or difference [95% CI]"].startswith("difference")


def test_where_the_cost_goes(tmp_path):
    env = "PowerGym-13Bus-v0"
    for seed, (vol, ctrl, loss) in enumerate([(-1.0, -2.0, -4.0), (-3.0, -2.0, -4.5)]):
        run = dict(env=env, algo="intsac", seed=seed, timesteps=100, eval_freq=100, eval_episodes=1)
        terms = {"vol_reward": vol, "ctrl_reward": ctrl, "power_loss_ratio": -loss / 10, "converged": 24.0}
        write_atomic(result_path(tmp_path, env, "intsac", seed), dict(
            format=FORMAT, status="done", preset="powergym", run=run, hyperparams={}, wall_time=1.0,
            curve=[dict(timesteps=100, mean=vol + ctrl + loss, std=0.0, wall=1.0, returns=[vol + ctrl + loss],
                        terms=terms)]))
    curve_result(tmp_path, env, "ppo", 0, [-9.0])  # no terms recorded (an older result file): no row
    text = report.write_report(tmp_path)
    rows = report.parse_table(text, report.TERM_COLUMNS)
    assert [row["algorithm"] for row in rows] == ["intsac"]
    assert rows[0]["final return"] == "-8.25" and rows[0]["seeds"] == "2"
    # the std over seeds is the sample's (ddof 1): sqrt(2) for -1 and -3, sqrt(2) / 4 for -4 and -4.5
    assert rows[0]["voltage violations (vol_reward)"] == "-2 ± 1.4"
    assert rows[0]["control (ctrl_reward)"] == "-2 ± 0"
    assert rows[0]["power losses (the rest)"] == "-4.25 ± 0.35"


@pytest.mark.parametrize("env_id", ["PowerGym-13Bus-v0", "PowerGym-8500Node-v0"])
def test_eval_days_validation_trains_on_fit_days_and_evaluates_on_validation_days(tmp_path, powergym_data_env,
                                                                                  env_id):
    from sb3_intsac.envs.powergym.env import profile_split

    args = ["--preset", "powergym", "--envs", env_id, "--algos", "intsac", "--seeds", "1", "--out", str(tmp_path)]
    test_run, = compare.make_runs(compare.parse_args(args))
    run, = compare.make_runs(compare.parse_args([*args, "--eval-days", "validation"]))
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
        compare.make_runs(compare.parse_args(["--envs", "Pendulum-v1", "--algos", "sac", "--eval-days", "validation",
                                              "--out", str(tmp_path)]))
    with pytest.raises(SystemExit) as exit_info:  # the days of one env setting for both envs: refused
        compare.parse_args(["--envs", "PowerGym-13Bus-v0", "--env-kwargs", "load_profiles='fit'"])
    assert exit_info.value.code == 2 and "load_profiles is set by --eval-days" in capsys.readouterr().err


def test_presets_and_overrides(tmp_path, powergym_data_env):
    runs = compare.make_runs(compare.parse_args(["--preset", "powergym", "--envs", "PowerGym-8500Node-v0",
                                                 "--seeds", "2", "--update-to-data", "0.25"]))
    assert [(r.algo, r.seed) for r in runs] == [(a, s) for a in ("intsac", "ppo", "random", "dss") for s in (0, 1)]
    assert all(r.env_kwargs == {"substitute_load_shape": True} for r in runs)
    assert all(r.eval_env_kwargs["load_profiles"] == "test" for r in runs)
    assert [r.update_to_data for r in runs if r.seed == 0] == [0.25, None, None, None]
    rao = compare.make_runs(compare.parse_args(["--preset", "gumbel-rao"]))
    assert {(r.env, r.algo) for r in rao} == {("Pendulum-v1", "intsac-d17"), ("Pendulum-v1", "intsac-d17-gr8"),
                                                   ("PowerGym-13Bus-v0", "intsac"), ("PowerGym-13Bus-v0", "intsac-gr8")}
    bullet = compare.make_runs(compare.parse_args(["--preset", "bullet", "--envs", "ReacherBulletEnv-v0"]))
    assert {r.algo for r in bullet} == {"sac", "intsac-d9", "intsac-d17"} and len(bullet) == 9
    assert {(r.timesteps, r.eval_freq) for r in bullet} == {(1_000_000, 10_000)}
    later = compare.make_runs(compare.parse_args(["--preset", "bullet", "--envs", "ReacherBulletEnv-v0", "--algos",
                                                  "sac", "--seeds", "2", "--first-seed", "3"]))
    assert [r.seed for r in later] == [3, 4]
    assert later[0] == next(r for r in compare.make_runs(compare.parse_args(
        ["--preset", "bullet", "--envs", "ReacherBulletEnv-v0", "--algos", "sac", "--seeds", "5"])) if r.seed == 3)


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


def test_statistics():
    assert statistics.interquartile_mean(np.array([100.0, 1.0, 2.0, 3.0, 4.0, -100.0, 5.0, 6.0])) == pytest.approx(3.5)
    assert statistics.interquartile_mean(np.array([1.0, 2.0, 9.0])) == pytest.approx(4.0)
    estimate, low, high = statistics.bootstrap_ci(np.array([2.0, 2.2, 1.8]), np.array([1.0, 1.1, 0.9]), "ratio")
    assert estimate == pytest.approx(2.0) and low < 2.0 < high and 1.5 < low and high < 2.6
    estimate, low, high = statistics.bootstrap_ci(np.array([5.0, 5.0]), np.array([1.0, 3.0]), "difference")
    assert (estimate, low, high) == pytest.approx((3.0, 2.0, 4.0))


def test_result_files_are_checked(tmp_path):
    path = tmp_path / "seed_0.json"
    good = dict(format=FORMAT, status="done", run=dict(env="E", algo="a", seed=0, timesteps=1, eval_freq=1,
                                                       eval_episodes=1),
                curve=[dict(timesteps=1, mean=1.0, std=0.0, wall=0.1)], wall_time=0.1)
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
    result = subprocess.run([sys.executable, "-m", "benchmarks.report", str(tmp_path)], cwd=REPO,
                            capture_output=True, text=True, timeout=60)
    assert result.returncode == 2 and "no finished result file" in result.stderr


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
        entropy_sweep.write_atomic(tmp_path / f"sac_s{seed}.json",
                                   {**result, "setting": "sac", "n_bins": None, "seed": seed, "curve": curve})
    row = next(line for line in entropy_sweep.table(tmp_path).splitlines() if line.startswith("| gumbel 0.5 |"))
    difference, low, high = statistics.bootstrap_ci(np.array([-150.0, -700.0, -900.0]), np.array([-200.0, -400.0]),
                                                "difference")
    assert round(difference) == -283 and row.endswith(f"| {difference:+.0f} [{low:+.0f}, {high:+.0f}] |")


def test_tuning_studies_score_on_validation_days_and_resume(tmp_path, powergym_data_env):
    import optuna

    from benchmarks import tune

    args = tune.parse_args(["--envs", "PowerGym-13Bus-v0", "--trials", "3", "--storage-dir", str(tmp_path / "st"),
                            "--out", str(tmp_path / "out")])
    command = tune.optimize_command(args, "PowerGym-13Bus-v0", "intsac")
    # trials train on the fit days and are scored on the validation days: never on the test days
    assert command[command.index("--env-kwargs") + 1] == "load_profiles:'fit'"
    assert command[command.index("--eval-env-kwargs") + 1] == "load_profiles:'validation'"
    assert command[command.index("--max-total-trials") + 1] == "3" and "-optimize" in command
    assert tune.optimize_command(args, "PowerGym-13Bus-v0", "ppo")[4] == "ppo"  # the same budget for every algorithm
    # several workers share the study (the same journal and trial count) with their own sampler seeds
    second = tune.optimize_command(args, "PowerGym-13Bus-v0", "intsac", worker=1)
    assert second[second.index("--seed") + 1] == "1" and command[command.index("--seed") + 1] == "0"
    assert [a for a in second if a not in ("0", "1")] == [a for a in command if a not in ("0", "1")]

    # A study cut off by a kill: its running trial is marked failed (so it is replaced), the finished ones kept
    path = tmp_path / "st" / "intsac-PowerGym-13Bus-v0.log"
    path.parent.mkdir(parents=True)
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
    study = optuna.create_study(study_name="intsac-PowerGym-13Bus-v0", storage=storage, direction="maximize",
                                sampler=optuna.samplers.RandomSampler(seed=0))
    study.set_user_attr("policy", "MlpPolicy")  # rl_zoo3 keeps the entry so, without its n_timesteps
    sampled = []
    for value in (-9.0, -6.0, None):  # the last one is left running
        trial = study.ask()
        sampled.append(samplers.sample_intsac_params(trial, 1, 1, {}))  # the launcher's own search space
        trial.suggest_categorical("normalize", samplers.NORMALIZE_CHOICES)
        if value is not None:
            study.tell(trial, value)
    assert tune.fail_stale_trials(path, "intsac-PowerGym-13Bus-v0") == 1
    study = optuna.load_study(study_name="intsac-PowerGym-13Bus-v0", storage=storage)
    states = [t.state for t in study.trials]
    assert states.count(optuna.trial.TrialState.COMPLETE) == 2 and states[-1] == optuna.trial.TrialState.FAIL
    summary = tune.write_study(tmp_path / "out", path, "intsac-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "intsac")
    assert summary["finished"] == 2 and summary["best"]["value"] == -6.0
    rows = (tmp_path / "out" / "intsac-PowerGym-13Bus-v0.csv").read_text().splitlines()
    assert rows[0].startswith("number,state,value,minutes,one_minus_gamma") and len(rows) == 3

    # The best trial as the launcher's YAML entry: read back through the launcher, it gives the trial's arguments
    config = tmp_path / "out" / "intsac-PowerGym-13Bus-v0.yml"
    assert config.read_text().startswith("# intsac-PowerGym-13Bus-v0: trial 1, validation return -6.000, the best of 2")
    entry = yaml.safe_load(config.read_text())["PowerGym-13Bus-v0"]
    zoo.check_entry(dict(entry), "intsac")
    assert entry["n_timesteps"] == tune.launcher_budget("PowerGym-13Bus-v0", "intsac") == 1e5  # the YAML entry's
    assert entry.get("normalize", False) == study.trials[1].params["normalize"]
    manager = zoo.IntegerExperimentManager(argparse.Namespace(n_bins=None), "intsac", "PowerGym-13Bus-v0",
                                           str(tmp_path / "logs"), config=str(config))
    hyperparams, _ = manager.read_hyperparameters()
    assert zoo.evaluate_policy_kwargs(hyperparams.pop("policy_kwargs")) == sampled[1].pop("policy_kwargs")
    assert {key: hyperparams[key] for key in sampled[1]} == sampled[1]
    with pytest.raises(TypeError, match="cannot write"):
        tune.python_source(dict(features_extractor_class=object))

    # --top 2: the next best trial's entry too, under its number (to be scored again at a full budget)
    tune.write_study(tmp_path / "top", path, "intsac-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "intsac", top=2)
    assert sorted(p.name for p in (tmp_path / "top").glob("*.yml")) == [
        "intsac-PowerGym-13Bus-v0-trial0.yml", "intsac-PowerGym-13Bus-v0.yml"]
    second = tmp_path / "top" / "intsac-PowerGym-13Bus-v0-trial0.yml"
    assert second.read_text().startswith("# intsac-PowerGym-13Bus-v0: trial 0, validation return -9.000, "
                                         "number 2 by validation return of 2 finished trials")
    manager = zoo.IntegerExperimentManager(argparse.Namespace(n_bins=None), "intsac", "PowerGym-13Bus-v0",
                                           str(tmp_path / "logs"), config=str(second))
    hyperparams, _ = manager.read_hyperparameters()
    assert zoo.evaluate_policy_kwargs(hyperparams.pop("policy_kwargs")) == sampled[0].pop("policy_kwargs")
    assert {key: hyperparams[key] for key in sampled[0]} == sampled[0]
    with pytest.raises(ValueError, match=r"no complete trial 2 \(complete: 0, 1\)"):  # trial 2 failed
        tune.tuned_entry(path, "intsac-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "intsac", trial=2)


def test_tuning_params_reach_every_trial_and_the_entry(tmp_path, powergym_data_env):
    import optuna

    from benchmarks import tune

    args = tune.parse_args(["--envs", "PowerGym-13Bus-v0", "--params", "env_wrapper=sb3_intsac.wrappers.FiniteHorizon",
                            "--discount-range", "0.8", "0.9999", "--storage-dir", str(tmp_path), "--out", str(tmp_path)])
    command = tune.optimize_command(args, "PowerGym-13Bus-v0", "ppo")
    assert command[-2:] == ["-params", "env_wrapper:'sb3_intsac.wrappers.FiniteHorizon'"]  # rl_zoo3's syntax, last
    assert command[command.index("--discount-range") + 1:][:2] == ["0.8", "0.9999"]

    path = tmp_path / "ppo-PowerGym-13Bus-v0.log"
    storage = optuna.storages.JournalStorage(optuna.storages.journal.JournalFileBackend(str(path)))
    study = optuna.create_study(study_name="ppo-PowerGym-13Bus-v0", storage=storage, direction="maximize",
                                sampler=optuna.samplers.RandomSampler(seed=0))
    for key, value in dict(policy="MlpPolicy", command=" ".join(command)).items():
        study.set_user_attr(key, value)  # as rl_zoo3 records them
    trial = study.ask()
    zoo.HYPERPARAMS_SAMPLER["ppo"](trial, 1, 1, {})
    study.tell(trial, -7.0)
    entry = tune.tuned_entry(path, "ppo-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "ppo", args.params)
    assert entry["env_wrapper"] == "sb3_intsac.wrappers.FiniteHorizon" and entry["policy"] == "MlpPolicy"
    config = tune.write_entry(tmp_path, path, "ppo-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "ppo", args.params)
    manager = zoo.IntegerExperimentManager(argparse.Namespace(n_bins=None), "ppo", "PowerGym-13Bus-v0",
                                           str(tmp_path / "logs"), config=str(config))
    hyperparams, _ = manager.read_hyperparameters()
    assert hyperparams["env_wrapper"] == ["sb3_intsac.wrappers.FiniteHorizon"]  # the launcher's list of wrappers
    # an entry is never written with other --params than its study's trials ran with
    for other in ([], [("env_wrapper", "sb3_intsac.wrappers.Discretize")]):
        with pytest.raises(ValueError, match="was not run with these --params"):
            tune.tuned_entry(path, "ppo-PowerGym-13Bus-v0", "PowerGym-13Bus-v0", "ppo", other)


def test_threads_table_gives_the_ratio_per_condition():
    from benchmarks.probes import threads

    rows = [dict(condition="alone", threads="1 thread", seconds=100.0), dict(condition="alone", threads="default",
            seconds=150.0), dict(condition="beside a busy process", threads="1 thread", seconds=120.0),
            dict(condition="beside a busy process", threads="default", seconds=600.0)]
    lines = threads.table(rows).splitlines()
    assert lines[2] == "| alone | 100 s | 150 s | 1.50 |"
    assert lines[3] == "| beside a busy process | 120 s | 600 s | 5.00 |"
    assert threads.THREADS["1 thread"] == ["--num-threads", "1"]  # rl_zoo3's flag; -1 is torch's default


def test_a_full_disk_names_the_file_and_the_space_and_keeps_the_previous_checkpoint(tmp_path, monkeypatch):
    import errno

    from stable_baselines3.common.env_util import make_vec_env

    from benchmarks.runner import checkpoint as ckpt
    from benchmarks.runner.results import write_atomic
    from sb3_intsac import Discretize, IntegerSAC

    env = make_vec_env("Pendulum-v1", n_envs=1, seed=0, wrapper_class=Discretize, wrapper_kwargs=dict(n_bins=5))
    model = IntegerSAC("MlpPolicy", env, learning_starts=10, policy_kwargs=dict(net_arch=[16]), seed=0)
    run = dict(env="Pendulum-v1", algo="intsac-d5", seed=0, eval_freq=10, eval_episodes=1, timesteps=100)
    run_dir = tmp_path / "run"
    model.learn(20)
    first = ckpt.save(run_dir, model, env, run, [], [], 1.0, {}, [100])
    model.learn(20, reset_num_timesteps=False)

    def full(*args, **kwargs):
        raise OSError(errno.ENOSPC, "No space left on device")

    monkeypatch.setattr(model, "save_replay_buffer", full)  # after model.zip was written
    with pytest.raises(OSError, match="no space left on the device to write") as raised:
        ckpt.save(run_dir, model, env, run, [], [], 1.0, {}, [100])
    message = str(raised.value)
    assert raised.value.errno == errno.ENOSPC and str(run_dir / "step_40") in message
    assert "MiB are free" in message and f"the previous checkpoint {first} is kept" in message
    assert [path.name for path in run_dir.iterdir() if path.name != "lock"] == ["step_20"]  # no half-written one

    result = tmp_path / "results" / "seed_0.json"
    write_atomic(result, {"status": "done"})
    monkeypatch.setattr(Path, "write_text", full)  # the write into the temporary file beside it
    with pytest.raises(OSError, match=f"to write {result}: .* {result} is kept as it was"):
        write_atomic(result, {"status": "done"})
    assert [path.name for path in result.parent.iterdir()] == ["seed_0.json"]


@pytest.mark.skipif(not hasattr(os, "getuid"), reason="POSIX modes")
@pytest.mark.parametrize("umask, mode", [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_results_reports_and_figures_get_the_mode_the_umask_gives(tmp_path, umask, mode):
    from benchmarks.runner.results import write_text_atomic

    old = os.umask(umask)
    try:
        write_atomic(tmp_path / "result.json", {"a": 1})
        write_text_atomic(tmp_path / "table.md", "| a |\n")
    finally:
        os.umask(old)
    assert {(tmp_path / name).stat().st_mode & 0o777 for name in ("result.json", "table.md")} == {mode}

"""A run's checkpoints (``benchmarks.runner.checkpoint``): the newest kept, a corrupt or foreign one not read, a full
disk named, and the modes of what the runner writes."""

import os
from pathlib import Path

import pytest

from benchmarks.runner.results import write_atomic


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
    ckpt.save(
        run_dir, model, eval_env, {**run, "timesteps": model.num_timesteps - 3}, [], [], 1.0, {}, [model.num_timesteps - 3]
    )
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

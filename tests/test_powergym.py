"""PowerGym environments: fidelity to upstream's reference traces, gymnasium semantics, independence, errors.

The data folder comes from ``$SB3_INTSAC_POWERGYM_DATA`` (CI: ``../shared/powergym``), else
``<repo>/../shared/powergym``; it also holds the reference episodes in ``traces/``.
"""

from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("dss", reason="the PowerGym envs need the powergym extra (dss-python)")

import gymnasium as gym
from conftest import powergym_data_dir

import sb3_intsac.envs.powergym as pg
from sb3_intsac.envs.powergym import PowerGymEnv
from sb3_intsac.envs.powergym.env import parse_upstream_name, profile_split, reward_weights, upstream_scale


def _traces() -> list[str]:
    try:
        folder = powergym_data_dir() / "traces"
    except pytest.skip.Exception:
        return []
    return sorted(p.stem for p in folder.glob("*.npz"))


def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): (p.stat().st_size, p.stat().st_mtime_ns) for p in folder.rglob("*")}


# ---------------------------------------------------------------------------------------------- fidelity
@pytest.mark.parametrize("trace", _traces() or ["13Bus_0"])
def test_matches_reference_trace(data_dir, trace):
    ref = np.load(data_dir / "traces" / f"{trace}.npz")
    meta = json.loads(str(ref["meta_json"]))
    system, profile = meta["env_name"], meta["profile"]
    env = PowerGymEnv(system, data_dir=data_dir)
    w = reward_weights(system)
    assert [w[k] for k in ("power_w", "cap_w", "reg_w", "soc_w", "dis_w")] == [
        float(ref[k]) for k in ("power_w", "cap_w", "reg_w", "soc_w", "dis_w")
    ]
    assert env.cap_names == list(ref["cap_names"])
    assert env.reg_names == list(ref["reg_names"])
    assert env.bat_names == list(ref["bat_names"])
    assert env.load_names == list(ref["load_names"])
    assert env.bus_names == list(ref["bus_names"])
    assert env.bus_nnodes.tolist() == ref["bus_nnodes"].tolist()
    assert env.num_profiles == meta["num_profiles"]
    assert env.nvec.tolist() == meta["action_nvec"]
    np.testing.assert_allclose(env.profiles[profile].T, ref["load_mult"], rtol=0, atol=1e-12)

    for _episode in range(2):  # the second episode starts from a soft reset of a used circuit
        obs, info = env.reset(options={"load_profile": profile})
        assert info["load_profile"] == profile and info["converged"]
        np.testing.assert_allclose(obs, ref["obs0"], rtol=0, atol=1e-5)
        assert env.circuit.hour == 0
        for k, action in enumerate(ref["actions"]):
            obs, reward, terminated, truncated, info = env.step(action)
            np.testing.assert_allclose(obs, ref["obs"][k], rtol=0, atol=1e-5, err_msg=f"step {k}")
            assert reward == pytest.approx(ref["reward"][k], abs=1e-6)
            for key in (
                "power_loss_ratio",
                "vol_reward",
                "ctrl_reward",
                "av_cap_err",
                "av_reg_err",
                "av_dis_err",
                "av_soc_err",
                "av_soc",
            ):
                assert info[key] == pytest.approx(ref[f"info_{key}"][k], abs=1e-6), (key, k)
            assert info["converged"]
            assert not terminated and truncated == (k == 23)
            # internal device state against upstream's read-backs
            np.testing.assert_array_equal(env.bat_state, ref["bat_state"][k + 1])
            np.testing.assert_allclose(env.bat_kwh, ref["bat_kwh"][k + 1], atol=0)
            np.testing.assert_allclose(env.bat_actual_kw, ref["bat_actual_kw"][k + 1], atol=1e-6)
            np.testing.assert_allclose(env.circuit.regulator_taps(), ref["reg_tap"][k + 1], atol=1e-12)
            np.testing.assert_array_equal(env.circuit.capacitor_states(), ref["cap_state"][k + 1])
            assert env.circuit.losses_kw() == pytest.approx(ref["loss_kw"][k + 1][0], abs=1e-6)
            assert env.circuit.hour == ref["hour"][k + 1]
        assert sum(ref["reward"]) == pytest.approx(float(np.sum(ref["reward_check"])), abs=1e-9)


@pytest.mark.parametrize("system, n_loads, n_profiles", [("13Bus", 15, 73), ("34Bus", 68, 16), ("123Bus", 91, 16)])
def test_profiles_follow_upstreams_block_rule(data_dir, system, n_loads, n_profiles):
    """Load j's profile e is rows j*24*E + 24*e ... +23 of the sorted, concatenated loadshape CSVs."""
    env = PowerGymEnv(system, data_dir=data_dir)
    assert (len(env.load_names), env.num_profiles) == (n_loads, n_profiles)
    folder = data_dir / "systems" / system / "loadshape"
    files = sorted(p for p in os.listdir(folder) if "loadshape" in p.lower() and p.lower().endswith(".csv"))
    assert [p.name for p in env.loadshape_files] == files
    series = np.concatenate([np.loadtxt(folder / f) for f in files])
    rng = np.random.default_rng(0)
    for e, j in zip(rng.integers(0, n_profiles, 5), rng.integers(0, n_loads, 5)):
        start = j * 24 * n_profiles + e * 24
        np.testing.assert_array_equal(env.profiles[e, j], series[start : start + 24])
    env.reset(options={"load_profile": int(e)})
    shapes = env.circuit.dss.ActiveCircuit.LoadShapes
    shapes.Name = f"loadshape_{env.load_names[j]}"
    np.testing.assert_array_equal(shapes.Pmult, series[start : start + 24])


def test_soft_reset_is_bit_identical_to_recompile(data_dir):
    """The default soft reset gives the very numbers of upstream's recompile-every-reset."""
    soft = PowerGymEnv("34Bus", data_dir=data_dir)
    compiled = PowerGymEnv("34Bus", data_dir=data_dir, reset_mode="compile")
    rng = np.random.default_rng(1)
    for profile in (3, 3, 11):
        actions = rng.integers(0, soft.nvec, size=(6, len(soft.nvec)))
        a, _ = soft.reset(options={"load_profile": profile})
        b, _ = compiled.reset(options={"load_profile": profile})
        np.testing.assert_array_equal(a, b)
        for action in actions:
            a, ra, *_ = soft.step(action)
            b, rb, *_ = compiled.step(action)
            np.testing.assert_array_equal(a, b)
            assert ra == rb


# ---------------------------------------------------------------------------------------------- gymnasium
def test_gymnasium_semantics(data_dir):
    env = gym.make("PowerGym-13Bus-v0", data_dir=data_dir)
    assert env.spec.max_episode_steps == 24
    obs, info = env.reset(seed=3)
    assert obs.dtype == np.float32 and obs in env.observation_space
    assert info["load_profile"] in env.unwrapped.profile_pool
    again, info2 = env.reset(seed=3)
    assert info2["load_profile"] == info["load_profile"]
    np.testing.assert_array_equal(obs, again)
    for k in range(24):
        obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
        assert obs.dtype == np.float32 and obs in env.observation_space
        assert isinstance(reward, float) and np.isfinite(reward)
        assert terminated is False and truncated == (k == 23)
        assert reward == pytest.approx(
            -env.unwrapped.power_w * info["power_loss_ratio"] + info["vol_reward"] + info["ctrl_reward"], abs=1e-12
        )
    # train/test split: even/odd profile indices, drawn from the env's RNG
    unwrapped = env.unwrapped
    assert unwrapped.num_profiles == 73
    assert set(unwrapped.profile_pool.tolist()) == set(range(0, 73, 2))
    test_env = PowerGymEnv("13Bus", data_dir=data_dir, load_profiles="test")
    drawn = {test_env.reset(seed=s)[1]["load_profile"] for s in range(30)}
    assert drawn <= set(range(1, 73, 2)) and len(drawn) > 5
    only = PowerGymEnv("13Bus", data_dir=data_dir, load_profiles=[5, 7])
    assert {only.reset()[1]["load_profile"] for _ in range(20)} == {5, 7}


@pytest.mark.parametrize("num_profiles", [73, 16, 5])
def test_profile_splits(num_profiles):
    """fit and validation cut the training days in two; neither touches a test day."""
    split = {name: set(profile_split(num_profiles, name).tolist()) for name in ("train", "test", "fit", "validation")}
    assert split["train"] | split["test"] == set(range(num_profiles)) and not split["train"] & split["test"]
    assert split["fit"] | split["validation"] == split["train"] and not split["fit"] & split["validation"]
    assert split["fit"] and split["validation"]
    assert profile_split(1, "validation").tolist() == profile_split(1, "test").tolist() == [0]
    with pytest.raises(ValueError, match="'validation'.*not 'valid'"):
        profile_split(num_profiles, "valid")


def test_device_state_reports_the_action_taken(data_dir):
    env = PowerGymEnv("13Bus", data_dir=data_dir)
    with pytest.raises(RuntimeError, match="reset"):
        env.device_state()
    env.reset(options={"load_profile": 4})
    action = np.array([1, 0, 3, 17, 30, 20])  # 2 capacitors, 3 regulators, 1 battery (20: discharging)
    obs, *_ = env.step(action)
    state = env.device_state()
    assert state["hour"] == 1 and state["load_profile"] == 4
    assert state["capacitors"].tolist() == [1, 0] and state["taps"].tolist() == [3, 17, 30]
    assert state["battery_kw"][0] > 0 and len(state["battery_soc"]) == 1
    np.testing.assert_allclose(state["voltages"], obs[: len(state["voltages"])], atol=1e-6)  # the observation's
    assert state["regulator_names"] == ["Regulator.reg1", "Regulator.reg2", "Regulator.reg3"]
    state["taps"][0] = 99  # a copy
    assert env.device_state()["taps"][0] == 3
    env.close()
    with pytest.raises(RuntimeError, match="closed"):
        env.device_state()


def test_validation_env_draws_validation_days(data_dir):
    env = PowerGymEnv("13Bus", data_dir=data_dir, load_profiles="validation")
    drawn = {env.reset(seed=s)[1]["load_profile"] for s in range(40)}
    assert drawn <= set(range(2, 73, 4)) and len(drawn) > 5


@pytest.mark.parametrize("kwargs", [{}, {"continuous_battery": True, "soc_penalty": True}, {"observation": "devices"}])
def test_env_checkers(data_dir, kwargs):
    from gymnasium.utils.env_checker import check_env

    env = gym.make("PowerGym-13Bus-v0", data_dir=data_dir, **kwargs)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        check_env(env.unwrapped)
    if "continuous_battery" not in kwargs:  # SB3 has no Tuple action spaces, so its checker is for the discrete-battery env
        from stable_baselines3.common.env_checker import check_env as sb3_check_env

        with warnings.catch_warnings():
            warnings.simplefilter("error")
            sb3_check_env(env.unwrapped)


def test_upstream_names_and_weights(data_dir):
    assert parse_upstream_name("123Bus_soc_s1.5") == {"system": "123Bus", "soc_penalty": True, "scale": 1.5}
    assert parse_upstream_name("34Bus_cbat_soc") == {"system": "34Bus", "continuous_battery": True, "soc_penalty": True}
    assert parse_upstream_name("13Bus_s15") == {"system": "13Bus", "scale": 15.0}
    assert parse_upstream_name("8500Node_s2.25")["scale"] == 2.25
    for bad in ("13bus", "13Bus_soc_cbat", "13Bus_s", "123Bus_s1.5x", "9Bus"):
        with pytest.raises(ValueError, match="unknown PowerGym env name"):
            parse_upstream_name(bad)
    # upstream's own regex (bug B9): one digit after the optional "x." part
    assert upstream_scale("13Bus_s15") == 1.0 and upstream_scale("13Bus_s10") == 1.0
    assert upstream_scale("13Bus_s2.25") == 2.2 and upstream_scale("13Bus_s1.5") == 1.5
    assert upstream_scale("13Bus_soc") is None
    assert reward_weights("123Bus", soc_penalty=True, scale=1.5)["soc_w"] == pytest.approx(500 / 33 * 2.25)
    assert reward_weights("8500Node") == {"power_w": 1.0, "cap_w": 1 / 33, "reg_w": 1 / 33, "soc_w": 0.0, "dis_w": 200 / 33}

    env = pg.make("13Bus_soc_s1.5", data_dir=data_dir)
    base = PowerGymEnv("13Bus", data_dir=data_dir)
    assert env.spec.id == "PowerGym-13Bus-v0"
    u = env.unwrapped
    assert u.scale == 1.5 and u.soc_w == pytest.approx(20 / 33 * 2.25) and u.dis_w == pytest.approx(1 / 33)
    np.testing.assert_allclose(u.profiles, 1.5 * base.profiles, rtol=1e-15)
    assert pg.make_upstream("13Bus_s15", data_dir=data_dir, upstream_scale_parsing=True).scale == 1.0


def test_soc_penalty_only_at_the_last_step(data_dir):
    env = PowerGymEnv("13Bus", data_dir=data_dir, soc_penalty=True)
    env.reset(options={"load_profile": 0})
    discharge = np.array([1, 1, 16, 16, 16, 32])
    for k in range(24):
        _, _, _, truncated, info = env.step(discharge)
        soc_err = info["av_soc_err"]
        expected_ctrl = -(env.dis_w * 1.0 + (env.soc_w * soc_err if k == 23 else 0.0))
        if k > 0:
            assert info["ctrl_reward"] == pytest.approx(expected_ctrl, abs=1e-9) or info["av_dis_err"] < 1
    assert truncated and soc_err > 0


def test_continuous_battery_matches_discrete_levels(data_dir):
    """A Box command (i-16)/16 is the discrete level i while no energy limit is hit."""
    disc = PowerGymEnv("13Bus", data_dir=data_dir)
    cont = PowerGymEnv("13Bus", data_dir=data_dir, continuous_battery=True)
    disc.reset(options={"load_profile": 4})
    cont.reset(options={"load_profile": 4})
    assert isinstance(cont.action_space, gym.spaces.Tuple)
    for level in (24, 20, 16, 28):
        a, ra, *_ = disc.step(np.array([1, 0, 10, 20, 30, level]))
        b, rb, *_ = cont.step((np.array([1, 0, 10, 20, 30]), np.array([(level - 16) / 16], dtype=np.float32)))
        np.testing.assert_array_equal(a, b)
        assert ra == pytest.approx(rb, abs=1e-12)
    flat, *_ = cont.step(np.array([1, 0, 10, 20, 30, 0.25]))  # a flat vector works too
    assert flat in cont.observation_space


# ---------------------------------------------------------------------------------------------- independence
def test_independent_envs_and_unchanged_cwd(data_dir):
    cwd = os.getcwd()
    before = _snapshot(data_dir)
    rng = np.random.default_rng(0)
    specs = [("13Bus", 2), ("13Bus", 9), ("123Bus", 1)]
    actions = {}
    alone = {}
    for system, profile in specs:
        env = PowerGymEnv(system, data_dir=data_dir)
        acts = rng.integers(0, env.nvec, size=(24, len(env.nvec)))
        actions[(system, profile)] = acts
        obs = [env.reset(options={"load_profile": profile})[0]]
        obs += [env.step(a)[0] for a in acts]
        alone[(system, profile)] = np.array(obs)
        env.close()
    envs = {s: PowerGymEnv(s[0], data_dir=data_dir) for s in specs}
    together = {s: [e.reset(options={"load_profile": s[1]})[0]] for s, e in envs.items()}
    for k in range(24):
        for s, e in envs.items():
            together[s].append(e.step(actions[s][k])[0])
    for s in specs:
        np.testing.assert_array_equal(np.array(together[s]), alone[s], err_msg=str(s))
    assert os.getcwd() == cwd
    assert _snapshot(data_dir) == before, "the env wrote into the data folder"
    for e in envs.values():
        e.close()
        e.close()  # idempotent
        with pytest.raises(RuntimeError, match="closed"):
            e.reset()


def test_vec_envs_and_eval_callback(data_dir):
    from stable_baselines3 import PPO
    from stable_baselines3.common.callbacks import EvalCallback
    from stable_baselines3.common.env_util import make_vec_env
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv

    kwargs = {"data_dir": str(data_dir)}
    dummy = make_vec_env("PowerGym-13Bus-v0", n_envs=2, seed=0, vec_env_cls=DummyVecEnv, env_kwargs=kwargs)
    # SB3's default start method (forkserver) starts fresh interpreters: the module-prefixed id imports
    # the registration there
    sub = make_vec_env(
        "sb3_intsac.envs.powergym:PowerGym-13Bus-v0", n_envs=2, seed=0, vec_env_cls=SubprocVecEnv, env_kwargs=kwargs
    )
    a, b = dummy.reset(), sub.reset()
    np.testing.assert_array_equal(a, b)
    rng = np.random.default_rng(0)
    nvec = dummy.action_space.nvec
    for _ in range(30):  # crosses an episode end (auto-reset)
        act = rng.integers(0, nvec, size=(2, len(nvec)))
        oa, ra, da, _ = dummy.step(act)
        ob, rb, db, _ = sub.step(act)
        np.testing.assert_array_equal(oa, ob)
        np.testing.assert_array_equal(ra, np.float32(rb))  # DummyVecEnv keeps float32 rewards
        np.testing.assert_array_equal(da, db)
    sub.close()

    eval_env = make_vec_env("PowerGym-13Bus-v0", n_envs=1, seed=1, env_kwargs={**kwargs, "load_profiles": "test"})
    callback = EvalCallback(eval_env, n_eval_episodes=1, eval_freq=64, verbose=0)
    model = PPO("MlpPolicy", dummy, n_steps=32, batch_size=32, n_epochs=1, policy_kwargs={"net_arch": [32]}, seed=0)
    model.learn(128, callback=callback)
    # evaluated on the eval env (it starts at -inf): a day's return, costs only and bounded
    assert -200 < callback.last_mean_reward < 0


# ---------------------------------------------------------------------------------------------- errors
def test_bad_actions_name_the_device(data_dir):
    env = PowerGymEnv("13Bus", data_dir=data_dir)
    with pytest.raises(RuntimeError, match="reset"):
        env.step(np.zeros(6, dtype=int))
    env.reset(options={"load_profile": 0})
    good = np.array([1, 0, 16, 16, 16, 16])
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        env.step(good[:5])
    with pytest.raises(ValueError, match=r"shape \(6,\)"):
        env.step(good.reshape(2, 3))
    with pytest.raises(ValueError, match="Capacitor.cap2 must be in 0..1, got 2"):
        env.step(np.array([1, 2, 16, 16, 16, 16]))
    with pytest.raises(ValueError, match="Regulator.reg3 must be in 0..32, got 33"):
        env.step(np.array([1, 0, 16, 16, 33, 16]))
    with pytest.raises(ValueError, match="Battery.batt1 must be in 0..32, got -1"):
        env.step(np.array([1, 0, 16, 16, 16, -1]))
    with pytest.raises(ValueError, match="Regulator.reg2 must be in 0..32, got 1e[+]20"):  # not int64's wrap-around
        env.step(np.array([1, 0, 16, 1e20, 16, 16]))
    with pytest.raises(ValueError, match="Regulator.reg1 must be an integer, got 16.5"):
        env.step(np.array([1, 0, 16.5, 16, 16, 16]))
    with pytest.raises(ValueError, match="must be integers"):
        env.step(np.array(["a"] * 6))
    obs, *_ = env.step(good.astype(np.float32))  # integral floats are integers
    assert obs in env.observation_space
    cont = PowerGymEnv("13Bus", data_dir=data_dir, continuous_battery=True)
    cont.reset()
    with pytest.raises(ValueError, match=r"Battery.batt1 must be in \[-1, 1\]"):
        cont.step((good[:5], np.array([1.5])))
    with pytest.raises(ValueError, match="battery action must have shape"):
        cont.step((good[:5], np.array([0.5, 0.5])))
    with pytest.raises(ValueError, match="does not exist: 13Bus has 73 profiles"):
        env.reset(options={"load_profile": 73})
    with pytest.raises(ValueError, match="unknown reset options"):
        env.reset(options={"profile": 1})
    with pytest.raises(ValueError, match="unknown PowerGym system"):
        PowerGymEnv("14Bus", data_dir=data_dir)
    with pytest.raises(ValueError, match="scale must be a positive number"):
        PowerGymEnv("13Bus", data_dir=data_dir, scale=-1)


def test_missing_and_corrupt_data_files(data_dir, tmp_path):
    import shutil

    copy = tmp_path / "pg"
    # copyfile: the copies must be writable even where the data folder is read-only
    shutil.copytree(data_dir / "systems" / "13Bus", copy / "systems" / "13Bus", copy_function=shutil.copyfile)
    for p in [copy, *copy.rglob("*")]:
        p.chmod(0o755 if p.is_dir() else 0o644)
    PowerGymEnv("13Bus", data_dir=copy)  # a faithful copy works
    (copy / "systems" / "13Bus" / "IEEELineCodes.dss").unlink()
    missing = r"missing: .*IEEELineCodes\.dss.*python -m sb3_intsac\.envs\.powergym download"
    with pytest.raises(pg.PowerGymDataError, match=missing):
        PowerGymEnv("13Bus", data_dir=copy)
    shutil.copyfile(data_dir / "systems" / "13Bus" / "IEEELineCodes.dss", copy / "systems" / "13Bus" / "IEEELineCodes.dss")
    battery = copy / "systems" / "13Bus" / "Battery.csv"
    battery.write_text(battery.read_text().replace("200", "300"))
    with pytest.raises(pg.PowerGymDataError, match=r"corrupt: .*Battery\.csv.*SB3_INTSAC_POWERGYM_DATA"):
        PowerGymEnv("13Bus", data_dir=copy)
    with pytest.raises(pg.PowerGymDataError, match="does not exist"):
        PowerGymEnv("13Bus", data_dir=tmp_path / "nowhere")


def test_a_stray_loadshape_file_is_not_read_and_verify_reports_it(data_dir, tmp_path):
    import shutil
    import subprocess
    import sys

    copy = tmp_path / "pg"
    shutil.copytree(data_dir, copy, copy_function=shutil.copyfile, ignore=shutil.ignore_patterns("traces"))
    for p in [copy, *copy.rglob("*")]:
        p.chmod(0o755 if p.is_dir() else 0o644)
    loadshape = copy / "systems" / "13Bus" / "loadshape"
    original = loadshape / "LoadShape1.CSV"
    shutil.copyfile(original, loadshape / "LoadShape1 - Copy.csv")
    env = PowerGymEnv("13Bus", data_dir=copy)
    assert env.unwrapped.num_profiles == 73  # not 97: the copy is not a profile, so the days stay the same
    assert all("Copy" not in p.name for p in env.unwrapped.loadshape_files)
    np.testing.assert_array_equal(env.unwrapped.profiles, PowerGymEnv("13Bus", data_dir=data_dir).profiles)
    verify = subprocess.run(
        [sys.executable, "-m", "sb3_intsac.envs.powergym", "verify", str(copy)], capture_output=True, text=True, timeout=120
    )
    assert verify.returncode == 1
    assert "systems/13Bus/loadshape/LoadShape1 - Copy.csv" in verify.stderr and "not in the manifest" in verify.stderr
    (loadshape / "LoadShape1 - Copy.csv").unlink()
    verify = subprocess.run(
        [sys.executable, "-m", "sb3_intsac.envs.powergym", "verify", str(copy)], capture_output=True, text=True, timeout=120
    )
    assert verify.returncode == 0 and "all files match" in verify.stdout


def test_non_convergence_is_reported_not_raised(data_dir):
    env = PowerGymEnv("123Bus", data_dir=data_dir)
    env.reset(options={"load_profile": 0})
    env.circuit.command("Set Maxiterations=1")
    rng = np.random.default_rng(0)
    obs, reward, terminated, truncated, info = env.step(rng.integers(0, env.nvec))
    assert info["converged"] is False
    assert np.isfinite(reward) and obs in env.observation_space and not terminated
    for _ in range(23):  # the episode goes on to its time limit
        obs, reward, terminated, truncated, info = env.step(rng.integers(0, env.nvec))
        assert obs in env.observation_space and np.isfinite(reward)
    assert truncated
    # the next reset recompiles (restoring Maxiterations=50) and is exact again
    obs, info = env.reset(options={"load_profile": 0})
    ref = PowerGymEnv("123Bus", data_dir=data_dir).reset(options={"load_profile": 0})[0]
    assert info["converged"]
    np.testing.assert_array_equal(obs, ref)


# ---------------------------------------------------------------------------------------------- variants
def test_dss_control_baseline(data_dir):
    env = PowerGymEnv("13Bus", data_dir=data_dir, dss_control=True)
    agent = PowerGymEnv("13Bus", data_dir=data_dir)
    env.reset(options={"load_profile": 0})
    agent.reset(options={"load_profile": 0})
    total, moved = 0.0, False
    for _hour in range(24):
        obs, reward, _, _, info = env.step(None)  # the action is ignored
        total += reward
        assert obs in env.observation_space and info["converged"]
        assert info["av_dis_err"] == 0 and np.all(env.bat_cmd_kw == 0)
        moved |= bool(np.any(env.reg_tap_number != 32))
        assert info["av_reg_err"] == pytest.approx(np.abs(info["av_reg_err"]))
    assert moved, "OpenDSS's regulator controls never moved a tap"
    # all taps at 32 and caps closed is what the agent env does with a constant action
    idle = sum(agent.step(np.array([1, 1, 32, 32, 32, 16]))[1] for _ in range(24))
    assert total > idle, "utility control should beat leaving every tap at its maximum"


def test_corrected_physics_is_opt_in(data_dir):
    faithful = PowerGymEnv("123Bus", data_dir=data_dir)
    corrected = PowerGymEnv("123Bus", data_dir=data_dir, physics="corrected")
    with pytest.raises(ValueError, match="physics"):
        PowerGymEnv("123Bus", data_dir=data_dir, physics="fixed")
    action = np.array([1] * 4 + [16] * 7 + [32] * 4)
    for env in (faithful, corrected):
        env.reset(options={"load_profile": 0})
        env.step(action)
    # B6: upstream's mis-rated delta batteries (batt3, batt4) deliver about 2.5x the command
    ratio_f = -faithful.bat_actual_kw / faithful.bat_cmd_kw
    ratio_c = -corrected.bat_actual_kw / corrected.bat_cmd_kw
    assert ratio_f[2] > 2.0 and ratio_f[3] > 2.0
    assert np.all(ratio_c < 1.2) and np.all(ratio_c > 0.7)  # off-nominal voltage only (generator Model=1)
    gens = corrected.circuit.dss.ActiveCircuit.Generators
    gens.Name = "batt1"
    assert gens.kvar / gens.kW == pytest.approx(np.tan(np.arccos(0.95)))  # B5 fixed
    gens = faithful.circuit.dss.ActiveCircuit.Generators
    gens.Name = "batt1"
    assert gens.kvar / gens.kW == pytest.approx(1 / 0.95)
    assert corrected.bat_kwh[0] != round(corrected.bat_kwh[0])  # B7: no kWh rounding


@pytest.mark.parametrize("system", ["13Bus", "123Bus"])
def test_the_devices_observation_is_the_device_buses_voltages_and_four_statistics(data_dir, system):
    full = PowerGymEnv(system, data_dir=data_dir)
    small = PowerGymEnv(system, data_dir=data_dir, observation="devices")
    c = full.circuit
    device_buses = {b for kind in c.device_buses().values() for b in kind}
    assert None not in device_buses and len(device_buses) < len(c.bus_names)
    nodes = small._obs_nodes
    assert set(c.node_bus[nodes]) == device_buses  # every node of the devices' buses, no other
    assert len(nodes) == sum(c.bus_nnodes[b] for b in device_buses) and np.all(np.diff(nodes) > 0)
    n_devices = full.n_cap + full.n_reg + 2 * full.n_bat
    assert small.observation_space.shape == (len(nodes) + 4 + n_devices,)
    rng = np.random.default_rng(0)
    full_obs, _ = full.reset(options={"load_profile": 1})
    small_obs, _ = small.reset(options={"load_profile": 1})
    vol_reward = None  # the step's voltage term (none before the first step)
    for _ in range(6):
        voltages = full_obs[: c.num_nodes].astype(np.float64)
        assert small_obs in small.observation_space
        np.testing.assert_array_equal(small_obs[: len(nodes)], full_obs[nodes])
        np.testing.assert_array_equal(small_obs[len(nodes) + 4 :], full_obs[c.num_nodes :])
        lowest, highest, under, over = small_obs[len(nodes) : len(nodes) + 4]
        assert lowest == pytest.approx(voltages.min()) and highest == pytest.approx(voltages.max())
        if vol_reward is not None:  # the reward's voltage term is the two mean violations times the number of buses
            assert -(under + over) * len(c.bus_names) == pytest.approx(vol_reward, rel=1e-5, abs=1e-6)
        assert under >= 0 and over >= 0
        action = rng.integers(0, full.nvec)
        full_obs, reward, _, _, info = full.step(action)
        small_obs, small_reward, _, _, small_info = small.step(action)
        assert small_reward == reward and small_info == info  # the same env; only what it shows differs
        vol_reward = info["vol_reward"]
    with pytest.raises(ValueError, match="observation must be one of .*'nodes'.*'devices'.*not 'buses'"):
        PowerGymEnv(system, data_dir=data_dir, observation="buses")


def test_8500node_needs_its_load_shape_or_the_substitute(data_dir):
    if (data_dir / "systems" / "8500-Node" / "loadshape" / "bic_loadshape.csv").exists():
        pytest.skip("this data copy has bic_loadshape.csv")
    with pytest.raises(pg.PowerGymDataError, match=r"bic_loadshape\.csv.*substitute_load_shape=True"):
        PowerGymEnv("8500Node", data_dir=data_dir)
    env = gym.make("PowerGym-8500Node-v0", data_dir=data_dir, substitute_load_shape=True)
    u = env.unwrapped
    assert u.num_profiles == 1 and len(u.load_names) == 1177 and u.obs_dim == 8573
    assert (u.n_cap, u.n_reg, u.n_bat) == (10, 12, 10)
    obs, info = env.reset(seed=0)
    assert info["load_profile"] == 0 and obs in env.observation_space
    assert obs[: u.circuit.num_nodes].max() == pytest.approx(1.39, abs=0.01)  # B3: the over-voltaged reset state
    rng = np.random.default_rng(0)
    for _ in range(3):
        obs, reward, _, _, info = env.step(rng.integers(0, u.nvec))
        assert obs in env.observation_space and info["converged"] and np.isfinite(reward)
    small = PowerGymEnv("8500Node", data_dir=data_dir, substitute_load_shape=True, observation="devices")
    assert small.obs_dim == 84 and small.reset(seed=0)[0] in small.observation_space  # docs/powergym.md's count


def test_render_rgb_array(data_dir):
    env = gym.make("PowerGym-123Bus-v0", data_dir=data_dir, render_mode="rgb_array")
    env.reset(options={"load_profile": 0})
    first = env.render()
    assert first.dtype == np.uint8 and first.ndim == 3 and first.shape[2] == 3
    env.step(np.array([0] * 4 + [0] * 7 + [32] * 4))
    second = env.render()
    assert second.shape == first.shape and np.any(first != second)
    assert PowerGymEnv("13Bus", data_dir=data_dir).render() is None
    env.close()
    with pytest.raises(RuntimeError, match="the env is closed"):
        env.render()


# ---------------------------------------------------------------------------------------------- training
def test_ppo_trains_on_13bus(data_dir):
    from stable_baselines3 import PPO

    env = gym.make("PowerGym-13Bus-v0", data_dir=data_dir)
    model = PPO("MlpPolicy", env, n_steps=64, batch_size=32, n_epochs=2, policy_kwargs={"net_arch": [32]}, seed=0)
    before = [parameter.detach().clone() for parameter in model.policy.parameters()]
    model.learn(256)
    assert model.num_timesteps == 256
    assert any(not np.array_equal(a.numpy(), b.detach().numpy()) for a, b in zip(before, model.policy.parameters()))
    obs = env.reset(seed=0)[0]
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)
    # one categorical per device, over that device's integers (PPO's MultiCategorical on the MultiDiscrete space)
    distribution = model.policy.get_distribution(model.policy.obs_to_tensor(obs)[0]).distribution
    assert [d.probs.shape[-1] for d in distribution] == env.unwrapped.nvec.tolist()


@pytest.mark.parametrize("kind", ["IntegerSAC", "SAC(IntegerSACPolicy)"])
def test_integer_sac_trains_on_13bus(data_dir, kind):
    from stable_baselines3 import SAC

    from sb3_intsac import IntegerSAC, IntegerSACPolicy, MultiDiscreteToBox

    env = gym.make("PowerGym-13Bus-v0", data_dir=data_dir)
    params = dict(learning_starts=100, batch_size=32, buffer_size=1000, train_freq=2, policy_kwargs={"net_arch": [32]}, seed=0)
    if kind == "IntegerSAC":
        model = IntegerSAC("MlpPolicy", env, **params)
    else:
        model = SAC(IntegerSACPolicy, MultiDiscreteToBox(env), **params)
    model.learn(200)
    nvec = env.action_space.nvec
    buffer = model.replay_buffer.actions[:200, 0]
    assert np.array_equal((buffer + 1) / 2 * (nvec - 1), np.round((buffer + 1) / 2 * (nvec - 1)))  # on the grid
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    if kind != "IntegerSAC":
        action = MultiDiscreteToBox(env).action(action)
    assert env.action_space.contains(np.asarray(action))


@pytest.mark.parametrize("finite_horizon", [False, True])
def test_the_day_end_is_a_time_limit_unless_finite_horizon(data_dir, finite_horizon):
    """SB3's buffer: the day's end is a timeout (bootstrapped) as upstream has it, a terminal state with FiniteHorizon."""
    from sb3_intsac import FiniteHorizon, IntegerSAC

    env = gym.make("PowerGym-13Bus-v0", data_dir=data_dir)
    env = FiniteHorizon(env) if finite_horizon else env
    model = IntegerSAC("MlpPolicy", env, learning_starts=100, buffer_size=100, policy_kwargs={"net_arch": [32]}, seed=0)
    model.learn(48)
    buffer = model.replay_buffer
    ends = np.flatnonzero(buffer.dones[:48, 0])
    assert ends.tolist() == [23, 47]
    assert buffer.timeouts[ends, 0].tolist() == ([0, 0] if finite_horizon else [1, 1])
    hours = buffer.observations[:48, 0, -1]  # the time t/24 of each stored state, with FiniteHorizon
    if finite_horizon:
        assert np.allclose(hours, np.tile(np.arange(24) / 24, 2)) and np.allclose(buffer.next_observations[ends, 0, -1], 1)


def test_tap_rate_limit_masks_and_cuts_tap_moves(data_dir):
    """max_tap_change=k: action_masks() gives the taps within k of the current one; a larger move is cut to k."""
    from sb3_intsac.masks import check_mask

    plain = PowerGymEnv("13Bus", data_dir=data_dir)
    assert not hasattr(plain, "action_masks")  # no limit: no masks, nothing changes
    plain.close()
    env = PowerGymEnv("13Bus", data_dir=data_dir, max_tap_change=2)
    env.reset(seed=0, options={"load_profile": 0})
    mask = check_mask(env.action_masks(), env.nvec, "at reset")
    n_cap, n_reg = env.n_cap, env.n_reg
    assert mask[: 2 * n_cap].all() and mask[2 * n_cap + 33 * n_reg :].all()  # capacitors and batteries: free
    for r in range(n_reg):
        block = mask[2 * n_cap + 33 * r : 2 * n_cap + 33 * (r + 1)]
        assert np.flatnonzero(block).tolist() == [30, 31, 32]  # taps start at 32 each day
    action = env.action_space.sample()
    action[n_cap : n_cap + n_reg] = 0  # all the way down: cut to 30
    env.step(action)
    assert env.device_state()["taps"].tolist() == [30] * n_reg
    block = env.action_masks()[2 * n_cap : 2 * n_cap + 33]
    assert np.flatnonzero(block).tolist() == [28, 29, 30, 31, 32]
    with pytest.raises(ValueError, match="max_tap_change"):
        PowerGymEnv("13Bus", data_dir=data_dir, max_tap_change=0)
    env.close()
    # the ablation: the same limit, no masks offered (the agent is not told; the move is still cut)
    hidden = PowerGymEnv("13Bus", data_dir=data_dir, max_tap_change=2, tap_masks=False)
    assert not hasattr(hidden, "action_masks")
    hidden.reset(seed=0, options={"load_profile": 0})
    hidden.step(action)
    assert hidden.device_state()["taps"].tolist() == [30] * n_reg
    hidden.close()
    with pytest.raises(ValueError, match="give max_tap_change"):
        PowerGymEnv("13Bus", data_dir=data_dir, tap_masks=False)
    with pytest.raises(ValueError, match="tap_masks"):
        PowerGymEnv("13Bus", data_dir=data_dir, max_tap_change=2, tap_masks="no")


def test_relative_tap_actions_move_from_the_current_tap(data_dir):
    """tap_moves=k: each regulator's integer j moves its tap by j - k; the masks forbid only moves past 0 and 32."""
    from sb3_intsac.masks import check_mask

    env = PowerGymEnv("13Bus", data_dir=data_dir, tap_moves=2)
    n_cap, n_reg, n_bat = env.n_cap, env.n_reg, env.n_bat
    assert env.nvec.tolist() == [2] * n_cap + [5] * n_reg + [33] * n_bat
    env.reset(seed=0, options={"load_profile": 0})
    mask = check_mask(env.action_masks(), env.nvec, "at reset")
    blocks = mask[2 * n_cap : 2 * n_cap + 5 * n_reg].reshape(n_reg, 5)
    assert blocks.tolist() == [[True, True, True, False, False]] * n_reg  # at tap 32 only lower or stay
    hold = env.hold_action()
    assert hold[n_cap : n_cap + n_reg].tolist() == [2] * n_reg and hold[n_cap + n_reg :].tolist() == [16] * n_bat
    action = hold.copy()
    action[n_cap : n_cap + n_reg] = [0, 1, 2]  # down 2, down 1, stay
    _, _, _, _, info = env.step(action)
    assert env.device_state()["taps"].tolist() == [30, 31, 32]
    assert info["av_reg_err"] == pytest.approx(3 / n_reg)  # three taps moved, paid as such
    action[n_cap : n_cap + n_reg] = 2  # holding is the middle integer
    env.step(action)
    assert env.device_state()["taps"].tolist() == [30, 31, 32]
    # without masks a move past the end stops there
    unmasked = PowerGymEnv("13Bus", data_dir=data_dir, tap_moves=2, tap_masks=False)
    assert not hasattr(unmasked, "action_masks")
    unmasked.reset(seed=0, options={"load_profile": 0})
    action[n_cap : n_cap + n_reg] = 4
    unmasked.step(action)
    assert unmasked.device_state()["taps"].tolist() == [32] * n_reg
    for bad, message in (
        ({"tap_moves": 0}, "tap_moves must be a whole number between 1 and 32"),
        ({"tap_moves": 33}, "between 1 and 32"),
        ({"tap_moves": 2, "max_tap_change": 2}, "give one"),
    ):
        with pytest.raises(ValueError, match=message):
            PowerGymEnv("13Bus", data_dir=data_dir, **bad)
    env.close()
    unmasked.close()


def test_integer_sac_trains_within_the_tap_rate_limit(data_dir):
    from sb3_intsac import IntegerSAC

    env = PowerGymEnv("13Bus", data_dir=data_dir, max_tap_change=1)
    model = IntegerSAC(
        "MlpPolicy", env, learning_starts=48, batch_size=32, buffer_size=200, seed=0, policy_kwargs=dict(net_arch=[32])
    )
    model.learn(96)  # four days: two of warm-up, two of the policy
    from sb3_intsac.spaces import grid_index

    observations = model.replay_buffer.observations["observation"][:96, 0]
    start = observations.shape[1] - 2 * env.n_bat - env.n_reg
    current = np.rint((observations[:, start : start + env.n_reg] - 0.9) / (0.2 / 32))  # the tap at each state
    chosen = grid_index(model.replay_buffer.actions[:96, 0], env.nvec)[:, env.n_cap : env.n_cap + env.n_reg]
    # warm-up and the policy only ever chose taps within reach (the env would cut the others)
    assert np.abs(chosen - current).max() <= 1 and (chosen != current).any()
    env.close()

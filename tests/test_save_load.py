import subprocess
import sys
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.envs import IdentityEnvMultiDiscrete

from sb3_intsac import Discretize, IntegerSAC, IntegerSACPolicy, MultiDiscreteToBox

TINY = dict(learning_starts=50, batch_size=32, buffer_size=1000, seed=0)


def build(kind: str):
    if kind == "sac-policy":
        return SAC(IntegerSACPolicy, MultiDiscreteToBox(Discretize(gym.make("Pendulum-v1"), 9)),
                   policy_kwargs=dict(net_arch=[32], gumbel_temperature=0.5), **TINY)
    if kind == "intsac-box":
        return IntegerSAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[32], n_bins=17), **TINY)
    return IntegerSAC("MlpPolicy", IdentityEnvMultiDiscrete(dim=5, ep_length=20), ent_coef=0.05,
                      policy_kwargs=dict(net_arch=[32]), **TINY)


def observations(model, n=50):
    return np.stack([model.observation_space.sample() for _ in range(n)])


@pytest.mark.parametrize("kind", ["sac-policy", "intsac-box", "intsac-multidiscrete"])
def test_save_load_continue(kind, tmp_path):
    model = build(kind)
    model.learn(150)
    model.observation_space.seed(1)
    obs = observations(model)
    before, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "model.zip")

    cls = type(model)
    loaded = cls.load(tmp_path / "model.zip", env=model.get_env())
    after, _ = loaded.predict(obs, deterministic=True)
    assert np.array_equal(before, after)
    assert type(loaded.policy) is type(model.policy)
    assert np.array_equal(loaded.policy.nvec, model.policy.nvec)
    assert loaded.actor.action_dist.gumbel_temperature == model.actor.action_dist.gumbel_temperature
    assert loaded.target_entropy == model.target_entropy

    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.num_timesteps == 250

    # Policy alone (SB3's BasePolicy.save/load uses _get_constructor_parameters).
    model.policy.save(tmp_path / "policy.pth")
    policy = IntegerSACPolicy.load(tmp_path / "policy.pth")
    assert np.array_equal(policy.predict(obs, deterministic=True)[0], model.policy.predict(obs, deterministic=True)[0])

    # A fresh process, without the env.
    np.save(tmp_path / "obs.npy", obs)
    script = (
        "import sys, numpy as np, sb3_intsac\n"
        f"from {cls.__module__} import {cls.__name__} as cls\n"
        "m = cls.load(sys.argv[1])\n"
        "np.save(sys.argv[3], m.predict(np.load(sys.argv[2]), deterministic=True)[0])\n"
    )
    subprocess.run([sys.executable, "-c", script, str(tmp_path / "model.zip"), str(tmp_path / "obs.npy"),
                    str(tmp_path / "out.npy")], check=True)
    assert np.array_equal(np.load(tmp_path / "out.npy"), before)


def test_corrupt_file_gives_sb3_error(tmp_path):
    model = build("intsac-multidiscrete")
    model.save(tmp_path / "model.zip")
    data = (tmp_path / "model.zip").read_bytes()
    (tmp_path / "truncated.zip").write_bytes(data[: len(data) // 2])
    # SB3's own errors (a truncated archive loses its table of contents), never one from inside this package.
    with pytest.raises((zipfile.BadZipFile, ValueError, AssertionError), match="zip|No data found"):
        IntegerSAC.load(tmp_path / "truncated.zip")
    (tmp_path / "garbage.zip").write_bytes(b"not a zip file at all")
    with pytest.raises(ValueError, match="zip"):
        IntegerSAC.load(tmp_path / "garbage.zip")

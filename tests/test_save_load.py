import subprocess
import sys
import zipfile

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import NStepReplayBuffer, ReplayBuffer
from stable_baselines3.common.envs import IdentityEnvMultiDiscrete

from sb3_intsac import Discretize, IntegerSAC, IntegerSACPolicy, MultiDiscreteToBox

TINY = dict(learning_starts=50, batch_size=32, buffer_size=1000, seed=0)


def build(kind: str):
    if kind == "sac-policy":
        return SAC(
            IntegerSACPolicy,
            MultiDiscreteToBox(Discretize(gym.make("Pendulum-v1"), 9)),
            policy_kwargs=dict(net_arch=[32], gumbel_temperature=0.5),
            **TINY,
        )
    if kind == "intsac-box":
        return IntegerSAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(net_arch=[32], n_bins=17), **TINY)
    return IntegerSAC(
        "MlpPolicy", IdentityEnvMultiDiscrete(dim=5, ep_length=20), ent_coef=0.05, policy_kwargs=dict(net_arch=[32]), **TINY
    )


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
    subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "model.zip"), str(tmp_path / "obs.npy"), str(tmp_path / "out.npy")],
        check=True,
    )
    assert np.array_equal(np.load(tmp_path / "out.npy"), before)


IGNORED = "is ignored because a custom"  # SB3's warning that a buffer class set by hand gets no n-step returns


def test_n_step_returns_survive_a_load_without_sb3s_warning(tmp_path, recwarn):
    model = IntegerSAC("MlpPolicy", "Pendulum-v1", n_steps=2, policy_kwargs=dict(net_arch=[32], n_bins=5), **TINY)
    model.learn(100)
    model.save(tmp_path / "model.zip")
    loaded = IntegerSAC.load(tmp_path / "model.zip", env=model.get_env())
    assert type(loaded.replay_buffer) is NStepReplayBuffer and loaded.replay_buffer.n_steps == 2
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.replay_buffer.sample(8).discounts is not None
    assert not [w for w in recwarn if IGNORED in str(w.message)]


def test_sb3s_warning_stays_where_n_steps_is_really_ignored():
    with pytest.warns(UserWarning, match=IGNORED):
        IntegerSAC(
            "MlpPolicy", "Pendulum-v1", n_steps=2, replay_buffer_class=ReplayBuffer, policy_kwargs=dict(n_bins=5), **TINY
        )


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


@pytest.mark.parametrize("attach", ["load", "set_env"])
def test_predict_follows_the_env_the_model_is_attached_to(attach, tmp_path):
    """Same integers, another start: predict answers in the new env's space (10..12, not the saved 0..2)."""
    from gymnasium import spaces

    class Env(gym.Env):
        observation_space = spaces.Box(-1, 1, (2,), np.float32)

        def __init__(self, action_space):
            self.action_space = action_space

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return self.observation_space.sample(), {}

        def step(self, action):
            assert self.action_space.contains(np.asarray(action)), action  # the env's own integers only
            return self.observation_space.sample(), 0.0, False, False, {}

    env_with = Env

    model = IntegerSAC("MlpPolicy", env_with(spaces.MultiDiscrete([3, 3, 3])), policy_kwargs=dict(net_arch=[16]), **TINY)
    model.save(tmp_path / "model.zip")
    shifted = env_with(spaces.MultiDiscrete([3, 3, 3], start=[10, 10, 10]))
    if attach == "load":
        model = IntegerSAC.load(tmp_path / "model.zip", env=shifted)
    else:
        model.set_env(shifted)
    obs = observations(model, 20)
    actions, _ = model.predict(obs, deterministic=True)
    assert all(shifted.action_space.contains(a) for a in actions)
    assert model.env_action_space == shifted.action_space
    model.learn(60)  # training sends the new env its own integers
    # Another grid is refused, naming both
    other = env_with(spaces.MultiDiscrete([3, 3, 4]))
    with pytest.raises(ValueError, match=r"do not match: IntegerBox\(\[3, 3, 3\]\) != IntegerBox\(\[3, 3, 4\]\)"):
        if attach == "load":
            IntegerSAC.load(tmp_path / "model.zip", env=other)
        else:
            model.set_env(other)


def test_parameters_of_another_grid_or_algorithm_are_refused_by_name():
    from sb3_intsac import IntegerTQC

    def model(algorithm, n_bins):
        return algorithm(
            "MlpPolicy", Discretize(gym.make("Pendulum-v1"), n_bins=n_bins), policy_kwargs=dict(net_arch=[8]), seed=0
        )

    nine = model(IntegerSAC, 9)
    for other in (model(IntegerSAC, 5), model(IntegerTQC, 9)):
        with pytest.raises(
            ValueError,
            match=r"do not fit this IntegerSAC \(integer grid nvec=\[9\].*another "
            "algorithm, grid or network",
        ):
            nine.set_parameters(other.get_parameters())
    nine.set_parameters(model(IntegerSAC, 9).get_parameters())  # the same kind of model: fine


def test_the_flat_policy_refuses_a_dict_observation_by_name():
    from gymnasium import spaces

    class DictObservation(gym.Env):
        observation_space = spaces.Dict(position=spaces.Box(-1, 1, (2,)), speed=spaces.Box(-1, 1, (1,)))
        action_space = spaces.MultiDiscrete([3, 4])

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return self.observation_space.sample(), {}

        def step(self, action):
            return self.observation_space.sample(), 0.0, False, False, {}

    with pytest.raises(TypeError, match="takes flat observations, and this one is a Dict .* IntegerMultiInputPolicy"):
        SAC(IntegerSACPolicy, MultiDiscreteToBox(DictObservation()))

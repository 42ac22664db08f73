"""Mixed integer and continuous actions: the Tuple/Dict wrapper, the mixed policy, IntegerSAC, PowerGym _cbat."""

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import RecordActionEnv, assert_only_the_box_range_warning
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3 import SAC
from stable_baselines3.common.distributions import SquashedDiagGaussianDistribution
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_intsac import (
    IntegerBox,
    IntegerSAC,
    IntegerSACPolicy,
    MixedBox,
    MixedSACPolicy,
    MixedToBox,
    VecMixedToBox,
)
from sb3_intsac.distributions import IntegerDistribution
from sb3_intsac.spaces import grid_value

TINY = dict(learning_starts=100, batch_size=32, buffer_size=2000, seed=0, policy_kwargs=dict(net_arch=[32]))


class MixedTargetEnv(gym.Env):
    """
    A contextual bandit whose optimum needs both parts: hit the integer target c in {0..4} and the real target y.

    Reward ``2 - |a - c| / 2 - |x - y| / 2`` (2 at the optimum, only there; 1.07 on average for uniform actions):
    the integer's reward is ordinal, as the critic sees the integer as one grid value.
    """

    observation_space = spaces.Box(-1, 1, (2,), np.float32)
    action_space = spaces.Tuple((spaces.Discrete(5), spaces.Box(-2, 2, (1,), np.float32)))

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._draw(), {}

    def _draw(self):
        self.target_int, self.target_real = int(self.np_random.integers(5)), float(self.np_random.uniform(-2, 2))
        return np.array([self.target_int / 2 - 1, self.target_real / 2], np.float32)

    def step(self, action):
        a, x = action
        miss, error = abs(int(a) - self.target_int), abs(float(x[0]) - self.target_real)
        info = {"hit": float(miss == 0), "error": error}
        return self._draw(), 2 - miss / 2 - error / 2, False, False, info


MIXED_SPACES = {
    "tuple-multidiscrete-box": spaces.Tuple(
        (spaces.MultiDiscrete([2, 33, 5], start=[0, -16, 1]), spaces.Box(-1, 1, (2,), np.float32))
    ),
    "tuple-discrete-box": spaces.Tuple((spaces.Discrete(3, start=-1), spaces.Box(0, 10, (1,), np.float32))),
    "dict": spaces.Dict(
        power=spaces.Box(np.array([-5, 0], np.float32), np.array([5, 1], np.float32)),
        switch=spaces.Discrete(2),
        taps=spaces.MultiDiscrete([17, 3]),
    ),
}


def equal(a, b):
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(equal(a[k], b[k]) for k in a)
    if isinstance(a, tuple):
        return len(a) == len(b) and all(equal(x, y) for x, y in zip(a, b))
    return type(a) is type(b) and np.array_equal(a, b) and getattr(a, "dtype", None) == getattr(b, "dtype", None)


# ---------------------------------------------------------------------------------------------------- the wrapper
@pytest.mark.parametrize("name", MIXED_SPACES)
def test_round_trip_is_exact(name):
    space = MIXED_SPACES[name]
    space.seed(0)
    env = RecordActionEnv(space)
    wrapped = MixedToBox(env)
    wrapped.reset(seed=0)
    box = wrapped.action_space
    assert isinstance(box, MixedBox)
    for _ in range(100):
        original = space.sample()
        box_action = wrapped.layout.to_box(original)
        assert box.contains(box_action)
        wrapped.step(box_action)
        assert equal(env.received[-1], original), (env.received[-1], original)


def test_box_layout_integers_first():
    wrapped = MixedToBox(RecordActionEnv(MIXED_SPACES["dict"]))
    box = wrapped.action_space
    # Dict keys are sorted by gymnasium: power (Box 2), switch (Discrete 2), taps (MultiDiscrete [17, 3]).
    assert box.nvec.tolist() == [2, 17, 3] and box.n_continuous == 2
    np.testing.assert_array_equal(box.low, [0, 0, 0, -5, 0])
    np.testing.assert_array_equal(box.high, [1, 16, 2, 5, 1])
    action = wrapped.action(np.array([1, 7, 2, -2.5, 0.25], np.float32))
    assert action["switch"] == 1 and action["taps"].tolist() == [7, 2] and action["power"].tolist() == [-2.5, 0.25]


@pytest.mark.parametrize("name", MIXED_SPACES)
def test_check_env(name):
    env = MixedToBox(RecordActionEnv(MIXED_SPACES[name]))
    gym_check_env(env, skip_render_check=True)
    assert_only_the_box_range_warning(lambda: sb3_check_env(env, warn=True))


def test_mixed_box_samples_and_contains():
    box = MixedBox([2, 5], low=[-1.0], high=[3.0], seed=0)
    samples = np.array([box.sample() for _ in range(5000)])
    assert samples.dtype == np.float32 and all(box.contains(s) for s in samples[:200])
    assert np.array_equal(samples[:, :2], np.round(samples[:, :2]))
    for k, n in enumerate([2, 5]):
        assert np.abs(np.bincount(samples[:, k].astype(int), minlength=n) / len(samples) - 1 / n).max() < 0.03
    assert samples[:, 2].min() < -0.9 and samples[:, 2].max() > 2.9 and abs(samples[:, 2].mean() - 1) < 0.1
    assert not box.contains(np.array([0.5, 1, 0], np.float32))
    assert box.contains(np.array([1, 4, 0.123], np.float32))
    assert box == MixedBox([2, 5], [-1.0], [3.0])
    assert box != MixedBox([2, 5], [-1.0], [2.0]) and box != IntegerBox([2, 5])
    with pytest.raises(ValueError, match="low < high"):
        MixedBox([2], [1.0], [1.0])
    with pytest.raises(ValueError, match="infinite bounds a continuous part of a mixed action cannot be mapped"):
        MixedBox([2], [-np.inf], [1.0])
    with pytest.raises(ValueError, match="overflows float32 a continuous part of a mixed action"):
        MixedBox([2], [-3e38], [3e38])


@pytest.mark.parametrize(
    "bad, match",
    [
        (np.array([0.5, 0, 0, 0, 0]), "integer grid"),
        (np.array([0, 40, 0, 0, 0]), "integer grid"),
        (np.array([0, 0, 0, 1.5, 0]), "outside"),
        (np.array([0, 0, 0, np.nan, 0]), "outside"),
        (np.array([0, 0, 0, 0]), "shape"),
    ],
)
def test_bad_actions_are_rejected(bad, match):
    env = MixedToBox(RecordActionEnv(MIXED_SPACES["tuple-multidiscrete-box"]))
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(bad.astype(np.float32))
    assert env.unwrapped.received == []


def test_only_integer_entries_give_an_integer_box():
    space = spaces.Tuple((spaces.Discrete(4), spaces.MultiDiscrete([3, 2])))
    env = MixedToBox(RecordActionEnv(space))
    assert env.action_space == IntegerBox([4, 3, 2])
    assert equal(env.action(np.array([3, 2, 0], np.float32)), (np.int64(3), np.array([2, 0])))


def test_a_multibinary_entry_is_switches():
    """A MultiBinary entry is K binary dimensions, handed back in the entry's own dtype (int8)."""
    space = spaces.Tuple((spaces.Discrete(2), spaces.MultiBinary(2), spaces.Box(-1, 1, (1,), np.float32)))
    env = MixedToBox(RecordActionEnv(space))
    assert env.action_space.nvec.tolist() == [2, 2, 2]
    assert equal(
        env.action(np.array([1, 0, 1, 0.5], np.float32)), (np.int64(1), np.array([0, 1], np.int8), np.array([0.5], np.float32))
    )


@pytest.mark.parametrize(
    "space",
    [
        spaces.Dict(a=spaces.Discrete(2), b=spaces.Tuple((spaces.Discrete(2),))),
        spaces.Tuple((spaces.Box(-1, 1, (2,)),)),
        spaces.Tuple((spaces.Discrete(2), spaces.Box(-np.inf, np.inf, (1,)))),
    ],
    ids=["nested", "no-integer", "infinite-box"],
)
def test_unsupported_mixed_spaces(space):
    with pytest.raises((TypeError, ValueError), match="only hold|no integer entry|infinite"):
        MixedToBox(RecordActionEnv(space))
    with pytest.raises((TypeError, ValueError), match="only hold|no integer entry|infinite"):
        IntegerSAC("MlpPolicy", RecordActionEnv(space))


# ----------------------------------------------------------------------------------------------------- the policy
def test_log_prob_is_the_sum_of_both_parts():
    model = IntegerSAC("MlpPolicy", RecordActionEnv(MIXED_SPACES["tuple-multidiscrete-box"]), **TINY)
    actor = model.actor
    obs = th.as_tensor(np.random.default_rng(0).uniform(-1, 1, (256, 2)), dtype=th.float32)
    th.manual_seed(0)
    actions, log_prob = actor.action_log_prob(obs)
    assert actions.shape == (256, 5)
    for k, n in enumerate([2, 33, 5]):
        assert th.isin(actions[:, k], grid_value(th.arange(n, dtype=th.float32), th.tensor(float(n)))).all()
    assert (actions[:, 3:].abs() < 1).all()
    # The same draws, part by part: integers first, then the squashed Gaussian (with its tanh correction).
    th.manual_seed(0)
    logits, mean, log_std = actor.get_params(obs)
    integer = IntegerDistribution([2, 33, 5])
    x_int, log_prob_int = integer.log_prob_from_params(logits)
    gaussian = SquashedDiagGaussianDistribution(2)
    x_cont, log_prob_cont = gaussian.log_prob_from_params(mean, log_std)
    assert th.equal(actions, th.cat([x_int, x_cont], 1))
    assert th.allclose(log_prob, log_prob_int + log_prob_cont)
    u = th.atanh(x_cont.clamp(-1 + 1e-6, 1 - 1e-6))
    by_hand = th.distributions.Normal(mean, log_std.exp()).log_prob(u).sum(1) - th.log(1 - x_cont**2 + 1e-6).sum(1)
    assert th.allclose(log_prob_cont, by_hand, atol=1e-3)
    # The critic sees one flat action of K_int + K_cont numbers, not one-hot.
    assert model.critic.qf0[0].in_features == model.critic.features_extractor.features_dim + 5
    assert actor.logits.out_features == 40 and actor.mu.out_features == 2
    # Gradients reach both heads.
    (model.critic(obs, actions)[0].sum() - log_prob.sum()).backward()
    assert actor.logits.weight.grad.abs().sum() > 0 and actor.mu.weight.grad.abs().sum() > 0


def test_auto_target_entropy_combines_both_parts():
    model = IntegerSAC("MlpPolicy", MixedTargetEnv(), target_entropy_fraction=0.3, **TINY)
    assert isinstance(model.policy, MixedSACPolicy)
    assert model.target_entropy == pytest.approx(0.3 * np.log(5) - 1)
    with pytest.raises(TypeError, match="MixedSACPolicy"):
        IntegerSACPolicy(MixedTargetEnv.observation_space, MixedBox([5], [-2.0], [2.0]), lambda _: 1e-3)
    with pytest.raises(TypeError, match="MixedBox"):
        MixedSACPolicy(MixedTargetEnv.observation_space, IntegerBox([5]), lambda _: 1e-3)
    with pytest.raises(ValueError, match="carries nvec"):
        MixedSACPolicy(MixedTargetEnv.observation_space, MixedBox([5], [-2.0], [2.0]), lambda _: 1e-3, n_bins=3)


# ------------------------------------------------------------------------------------------------------ training
def on_grid(actions, nvec):
    return all(
        np.isin(actions[:, k], grid_value(np.arange(n, dtype=np.float32), np.float32(n))).all() for k, n in enumerate(nvec)
    )


@pytest.mark.parametrize("kind", ["intsac", "sac"])
def test_train_on_grid_and_predict_in_env_space(kind):
    env = RecordActionEnv(MIXED_SPACES["tuple-multidiscrete-box"])
    if kind == "sac":  # stock SB3 SAC with the mixed policy on the wrapper
        model = SAC(MixedSACPolicy, MixedToBox(env), **TINY)
    else:
        model = IntegerSAC("MlpPolicy", env, **TINY)
    model.learn(250)
    actions = model.replay_buffer.actions[:250, 0]
    assert on_grid(actions[:, :3], [2, 33, 5])  # warm-up and policy actions alike
    assert (np.abs(actions[:, 3:]) <= 1).all() and len(np.unique(actions[:, 3])) > 200
    assert len(env.received) == 250  # each one in the env's own space (RecordActionEnv checks)
    if kind == "intsac":
        single, _ = model.predict(np.zeros(2, np.float32), deterministic=True)
        assert env.action_space.contains(single)
        batch, _ = model.predict(np.zeros((3, 2), np.float32))
        assert len(batch) == 3 and all(env.action_space.contains(a) for a in batch)


def test_vec_env_and_evaluate_policy():
    venv = make_vec_env(MixedTargetEnv, n_envs=2, seed=0)
    model = IntegerSAC("MlpPolicy", venv, **TINY)
    assert isinstance(model.get_env(), VecMixedToBox) or isinstance(model.get_env().venv, VecMixedToBox)
    model.learn(200)
    returns, lengths = evaluate_policy(
        model, gym.wrappers.TimeLimit(MixedTargetEnv(), 10), n_eval_episodes=2, warn=False, return_episode_rewards=True
    )
    # The raw Tuple env took 10 actions per episode; each step pays between -2 (worst) and 2 (the optimum)
    assert lengths == [10, 10] and all(-20 <= r <= 20 for r in returns)


@pytest.mark.slow
def test_learns_both_parts():
    """The bandit's optimum needs the integer and the real target: after 1500 steps both are far from random."""
    model = IntegerSAC(
        "MlpPolicy",
        MixedTargetEnv(),
        learning_starts=100,
        batch_size=64,
        seed=0,
        gamma=0.0,
        learning_rate=3e-3,
        policy_kwargs=dict(net_arch=[64]),
    )
    model.learn(1500)
    env = MixedTargetEnv()
    obs, _ = env.reset(seed=1)
    hits, errors = [], []
    for _ in range(300):
        action, _ = model.predict(obs, deterministic=True)
        obs, _, _, _, info = env.step(action)
        hits.append(info["hit"])
        errors.append(info["error"])
    # Uniform actions: hit rate 0.2, mean error 4/3.
    assert np.mean(hits) > 0.6, np.mean(hits)
    assert np.mean(errors) < 0.3, np.mean(errors)


def test_save_load_and_determinism(tmp_path):
    def run(seed=3):
        model = IntegerSAC("MlpPolicy", MixedTargetEnv(), **{**TINY, "seed": seed})
        return model.learn(200)

    first, second = run(), run()
    assert np.array_equal(first.replay_buffer.actions[:200], second.replay_buffer.actions[:200])
    obs = np.random.default_rng(0).uniform(-1, 1, (50, 2)).astype(np.float32)
    before = first.predict(obs, deterministic=True)[0]
    assert equal(tuple(before), tuple(second.predict(obs, deterministic=True)[0]))
    first.save(tmp_path / "mixed.zip")
    loaded = IntegerSAC.load(tmp_path / "mixed.zip", env=MixedTargetEnv())
    assert type(loaded.policy) is MixedSACPolicy and loaded.action_space == first.action_space
    assert loaded.target_entropy == first.target_entropy
    assert equal(tuple(loaded.predict(obs, deterministic=True)[0]), tuple(before))
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.num_timesteps == 300
    first.policy.save(tmp_path / "policy.pth")
    policy = MixedSACPolicy.load(tmp_path / "policy.pth")
    assert np.array_equal(policy.predict(obs, deterministic=True)[0], first.policy.predict(obs, deterministic=True)[0])


def test_onnx_export_of_a_mixed_policy(tmp_path):
    pytest.importorskip("onnxruntime")
    from sb3_intsac.export import check_onnx, export_onnx

    model = IntegerSAC("MlpPolicy", RecordActionEnv(MIXED_SPACES["tuple-multidiscrete-box"]), **TINY)
    model.learn(150)
    report = check_onnx(export_onnx(model, tmp_path / "mixed.onnx"), model, n_observations=1000)
    assert report["integer_mismatches"] == 0 and report["max_float_error"] < 1e-5


# ------------------------------------------------------------------------------------------------------- PowerGym
@pytest.mark.parametrize("feeder", ["13Bus", "34Bus"])
def test_powergym_continuous_battery(feeder, powergym_data_env):
    """Upstream's _cbat variants: Tuple(MultiDiscrete capacitors and taps, Box battery power)."""
    pytest.importorskip("dss", reason="the PowerGym envs need the powergym extra (dss-python)")
    import sb3_intsac.envs.powergym  # noqa: F401 (registers the envs)

    env = gym.make(f"PowerGym-{feeder}-v0", continuous_battery=True)
    assert isinstance(env.action_space, spaces.Tuple)
    nvec = env.action_space[0].nvec.tolist()
    model = IntegerSAC("MlpPolicy", env, **TINY)
    assert isinstance(model.policy, MixedSACPolicy)
    assert model.action_space.nvec.tolist() == nvec and model.action_space.n_continuous == env.action_space[1].shape[0]
    model.learn(200)
    actions = model.replay_buffer.actions[:200, 0]
    assert on_grid(actions[:, : len(nvec)], nvec)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs, deterministic=True)
    assert env.action_space.contains(action)
    env.step(action)

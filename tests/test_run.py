import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.envs import FakeImageEnv, IdentityEnvMultiDiscrete, SimpleMultiObsEnv
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.noise import NormalActionNoise
from stable_baselines3.sac.policies import SACPolicy

from sb3_intsac import Discretize, IntegerSAC, IntegerSACPolicy, MultiDiscreteToBox
from sb3_intsac.common import DEFAULT_INITIAL_ENT_COEF
from sb3_intsac.spaces import grid_value

TINY = dict(learning_starts=100, batch_size=32, buffer_size=2000, policy_kwargs=dict(net_arch=[32]))


def identity_env():
    env = IdentityEnvMultiDiscrete(dim=3, ep_length=20)
    env.action_space.seed(0)  # the env draws its states from its action space
    return env


def on_grid(buffer_actions: np.ndarray, nvec) -> bool:
    nvec = np.asarray(nvec)
    grid = [grid_value(np.arange(n, dtype=np.float32), np.float32(n)) for n in nvec]
    return all(np.isin(buffer_actions[..., k], grid[k]).all() for k in range(len(nvec)))


def make_model(kind: str, env_name: str, ent_coef, seed=0, **kwargs):
    params = {**TINY, **kwargs, "ent_coef": ent_coef, "seed": seed}
    params["policy_kwargs"] = dict(params["policy_kwargs"])
    if env_name == "identity":
        env, nvec = identity_env(), [3, 3]
    else:
        env, nvec = gym.make("Pendulum-v1"), [9]
    if kind == "sac":  # stock SB3 SAC with the integer policy and the integer box
        if env_name != "identity":
            env = Discretize(env, 9)
        return SAC(IntegerSACPolicy, MultiDiscreteToBox(env), **params), nvec
    if env_name != "identity":
        params["policy_kwargs"]["n_bins"] = 9
    return IntegerSAC("MlpPolicy", env, **params), nvec


@pytest.mark.parametrize("kind", ["sac", "intsac"])
@pytest.mark.parametrize("env_name", ["identity", "pendulum"])
@pytest.mark.parametrize("ent_coef", [0.05, "auto"])
def test_train_on_grid(kind, env_name, ent_coef):
    model, nvec = make_model(kind, env_name, ent_coef)
    model.learn(300)
    actions = model.replay_buffer.actions[: model.replay_buffer.pos, 0]
    assert len(actions) == 300
    assert on_grid(actions, nvec)  # warm-up and policy actions alike, from the first step
    # One gradient step per env step after warm-up, and a real TD loss
    assert model._n_updates == 300 - model.learning_starts
    assert model.logger.name_to_value["train/critic_loss"] > 0
    # The critic sees K grid values, exactly the action size of continuous SAC (not sum(n_k) one-hot entries).
    first_layer = model.critic.qf0[0]
    assert first_layer.in_features == model.critic.features_extractor.features_dim + len(nvec)
    assert model.actor.logits.out_features == sum(nvec)


def test_warm_up_is_uniform_on_grid():
    model = IntegerSAC(
        "MlpPolicy", "Pendulum-v1", policy_kwargs=dict(n_bins=5, net_arch=[8]), learning_starts=3000, buffer_size=3000, seed=0
    )
    model.learn(3000)
    actions = model.replay_buffer.actions[:3000, 0, 0]
    values, counts = np.unique(actions, return_counts=True)
    assert np.array_equal(values, grid_value(np.arange(5, dtype=np.float32), np.float32(5)))
    assert np.abs(counts / 3000 - 0.2).max() < 0.04


@pytest.mark.parametrize("n_envs", [1, 2])
def test_discrete_env_predict_answers_in_env_space(n_envs):
    env = make_vec_env("CartPole-v1", n_envs=n_envs, seed=0)
    model = IntegerSAC("MlpPolicy", env, **TINY, seed=0)
    model.learn(200)
    actions, _ = model.predict(env.reset(), deterministic=True)
    assert actions.shape == (n_envs,) and np.issubdtype(actions.dtype, np.integer)
    single, _ = model.predict(np.zeros(4, np.float32))
    assert gym.spaces.Discrete(2).contains(int(single))
    # The raw env takes predict's actions: every step of every episode (CartPole pays 1 per step taken)
    returns, lengths = evaluate_policy(
        model, gym.make("CartPole-v1"), n_eval_episodes=2, warn=False, return_episode_rewards=True
    )
    assert returns == [float(length) for length in lengths] and min(lengths) >= 8


def test_auto_target_entropy_is_fraction_of_max_entropy():
    model = IntegerSAC("MlpPolicy", identity_env(), target_entropy_fraction=0.25, **TINY)
    assert model.target_entropy == pytest.approx(0.25 * 2 * np.log(3))
    fixed = IntegerSAC("MlpPolicy", identity_env(), target_entropy=0.7, **TINY)
    assert fixed.target_entropy == pytest.approx(0.7)


def test_auto_temperature_tracks_target():
    """With a tiny target the learned temperature falls; with the maximum as target it rises."""
    low = IntegerSAC("MlpPolicy", identity_env(), target_entropy_fraction=0.01, **{**TINY, "learning_starts": 50})
    high = IntegerSAC("MlpPolicy", identity_env(), target_entropy_fraction=1.0, **{**TINY, "learning_starts": 50})
    low.learn(400)
    high.learn(400)
    start = math.log(DEFAULT_INITIAL_ENT_COEF)  # where ent_coef="auto" starts
    assert low.log_ent_coef.item() < start < high.log_ent_coef.item()


def test_determinism():
    runs = []
    for _ in range(2):
        model, _ = make_model("intsac", "identity", "auto", seed=3)
        model.learn(250)
        obs = np.random.default_rng(0).integers(0, 3, size=(20, 2)).astype(np.float32)
        runs.append((model.replay_buffer.actions[:250].copy(), model.predict(obs, deterministic=True)[0]))
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])


def test_image_and_dict_observations():
    image = IntegerSAC(
        "CnnPolicy",
        FakeImageEnv(action_dim=2, screen_height=36, screen_width=36, discrete=True),
        learning_starts=20,
        batch_size=8,
        buffer_size=200,
        seed=0,
    )
    image.learn(40)
    assert image.action_space.nvec.tolist() == [2]
    multi = IntegerSAC("MultiInputPolicy", SimpleMultiObsEnv(), **TINY, seed=0)
    multi.learn(120)
    assert multi.predict(multi.env.reset(), deterministic=True)[0].shape == (1,)


class ActionSpaceEnv(gym.Env):
    observation_space = spaces.Box(-1, 1, (2,), np.float32)

    def __init__(self, action_space):
        self.action_space = action_space

    def reset(self, *, seed=None, options=None):
        return np.zeros(2, np.float32), {}

    def step(self, action):
        return np.zeros(2, np.float32), 0.0, False, False, {}


@pytest.mark.parametrize("space, message", [
    (spaces.MultiBinary([2, 2]), r"only flat \(1-D\) MultiBinary action spaces are supported, got shape \(2, 2\)"),
    (spaces.Text(5), "Text action spaces .* are not supported yet"),
    (spaces.Graph(spaces.Box(0, 1, (2,)), spaces.Discrete(2)), "Graph action spaces .* are not supported yet"),
], ids=["multibinary-2d", "text", "graph"])  # fmt: skip
def test_unsupported_action_spaces(space, message):
    # Tuple and Dict action spaces are supported (tests/test_mixed.py), flat MultiBinary too (tests/test_critics.py);
    # these are not, and the message names them
    with pytest.raises(TypeError, match=message):
        IntegerSAC("MlpPolicy", ActionSpaceEnv(space))


def test_bad_input():
    with pytest.raises(ValueError, match="n_bins"):
        IntegerSAC("MlpPolicy", "Pendulum-v1")  # a Box without a grid
    with pytest.raises(ValueError, match="n >= 2"):
        IntegerSAC("MlpPolicy", "Pendulum-v1", policy_kwargs=dict(n_bins=1))
    with pytest.raises(ValueError, match="infinite"):
        IntegerSAC("MlpPolicy", ActionSpaceEnv(spaces.Box(-np.inf, np.inf, (2,), np.float32)), policy_kwargs=dict(n_bins=5))
    with pytest.raises(ValueError, match="carries nvec"):
        IntegerSAC("MlpPolicy", identity_env(), policy_kwargs=dict(n_bins=4))
    with pytest.raises(ValueError, match="action_noise"):
        IntegerSAC("MlpPolicy", identity_env(), action_noise=NormalActionNoise(np.zeros(2), np.ones(2)))
    with pytest.raises(ValueError, match="gSDE"):
        IntegerSAC("MlpPolicy", identity_env(), use_sde=True)
    with pytest.raises(ValueError, match="use_sde=True is not supported"):
        SAC(IntegerSACPolicy, MultiDiscreteToBox(identity_env()), use_sde=True)
    with pytest.raises(TypeError, match="IntegerSACPolicy"):
        IntegerSAC(SACPolicy, identity_env())
    with pytest.raises(ValueError, match="target_entropy_fraction"):
        IntegerSAC("MlpPolicy", identity_env(), target_entropy_fraction=0)
    with pytest.raises(TypeError, match="Box action space"):
        IntegerSACPolicy(spaces.Box(-1, 1, (2,)), spaces.Discrete(3), lambda _: 1e-3)
    with pytest.raises(TypeError, match="log_std_init"):
        IntegerSACPolicy(spaces.Box(-1, 1, (2,)), spaces.Box(-1, 1, (2,)), lambda _: 1e-3, n_bins=3, log_std_init=-3)


@pytest.mark.parametrize(
    "broken, message",
    [
        ("observation", "observation the env returned at step 3 has NaN"),
        ("reward", "reward the env returned at step 3 has NaN"),
    ],
)
def test_a_nan_from_the_env_is_named_where_it_came_from(broken, message):
    class BrokenEnv(gym.Env):
        observation_space = spaces.Box(-1, 1, (2,), np.float32)
        action_space = spaces.MultiDiscrete([3])

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            self.t = 0
            return np.zeros(2, np.float32), {}

        def step(self, action):
            self.t += 1
            obs, reward = np.zeros(2, np.float32), 0.0
            if self.t == 3:
                obs, reward = (np.array([np.nan, 0], np.float32), 0.0) if broken == "observation" else (obs, np.nan)
            return obs, reward, False, False, {}

    model = IntegerSAC("MlpPolicy", BrokenEnv(), learning_starts=1, policy_kwargs=dict(net_arch=[8]), seed=0)
    with pytest.raises(ValueError, match=message):
        model.learn(10)
    with pytest.raises(ValueError, match="the observation has NaN or infinite entries"):
        model.predict(np.array([np.inf, 0], np.float32))


def test_a_budget_within_warm_up_warns_that_nothing_is_trained():
    import warnings

    model = IntegerSAC("MlpPolicy", identity_env(), learning_starts=100, policy_kwargs=dict(net_arch=[8]), seed=0)
    with pytest.warns(UserWarning, match="ends at step 60, not past learning_starts=100: no gradient step"):
        model.learn(60)
    assert model._n_updates == 0
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # past warm-up: no warning
        model.learn(60, reset_num_timesteps=False)
    assert model._n_updates > 0

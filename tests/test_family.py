"""The SAC family with integer actions: IntegerSAC, IntegerTQC and IntegerCrossQ share one set of integer extras.

Each test runs for the three algorithms (and, where it applies, for the stock parent with the integer policy), so
what IntegerSAC guarantees holds for TQC and CrossQ too.
"""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from conftest import RecordActionEnv
from gymnasium import spaces
from sb3_contrib import TQC, CrossQ
from sb3_contrib.common.torch_layers import BatchRenorm1d
from stable_baselines3 import SAC
from stable_baselines3.common.envs import IdentityEnvMultiDiscrete
from stable_baselines3.common.evaluation import evaluate_policy
from stable_baselines3.common.noise import NormalActionNoise

from sb3_intsac import (
    Discretize,
    IntegerCrossQ,
    IntegerCrossQPolicy,
    IntegerSAC,
    IntegerSACPolicy,
    IntegerTQC,
    IntegerTQCPolicy,
    MixedCrossQPolicy,
    MixedTQCPolicy,
    MultiDiscreteToBox,
)
from sb3_intsac.common import IntegerActionsMixin
from sb3_intsac.family import INTEGER_ALGORITHMS, algorithm_for_policy
from sb3_intsac.spaces import grid_value

# name: (integer algorithm, its stock parent, the integer policy)
FAMILY = {
    "intsac": (IntegerSAC, SAC, IntegerSACPolicy),
    "inttqc": (IntegerTQC, TQC, IntegerTQCPolicy),
    "intcrossq": (IntegerCrossQ, CrossQ, IntegerCrossQPolicy),
}
TINY = dict(learning_starts=100, batch_size=32, buffer_size=2000, seed=0)
NETS = dict(net_arch=[32])


def identity_env():
    env = IdentityEnvMultiDiscrete(dim=3, ep_length=20)
    env.action_space.seed(0)  # the env draws its states from its action space
    return env


def on_grid(buffer_actions: np.ndarray, nvec) -> bool:
    grid = [grid_value(np.arange(n, dtype=np.float32), np.float32(n)) for n in nvec]
    return all(np.isin(buffer_actions[..., k], grid[k]).all() for k in range(len(nvec)))


def make(name: str, stock: bool = False, **kwargs):
    algorithm, parent, policy = FAMILY[name]
    params = {**TINY, "policy_kwargs": dict(NETS), **kwargs}
    if stock:  # the parent as shipped, with the integer policy on the integer box
        return parent(policy, MultiDiscreteToBox(identity_env()), **params)
    return algorithm("MlpPolicy", identity_env(), **params)


def critic_action_sizes(model) -> set[int]:
    """The action sizes the critic receives during two gradient steps."""
    seen: set[int] = set()
    forward = model.critic.forward

    def recording(obs, actions):
        seen.add(actions.shape[-1])
        return forward(obs, actions)

    model.critic.forward = recording
    try:
        model.train(gradient_steps=2, batch_size=32)
    finally:
        del model.critic.forward
    return seen


def test_the_family_is_one_piece():
    for name, (algorithm, parent, policy) in FAMILY.items():
        assert INTEGER_ALGORITHMS[name] is algorithm
        assert issubclass(algorithm, IntegerActionsMixin) and issubclass(algorithm, parent)
        # the gradient step and the rollouts are the parent's own functions, not copies of them
        assert algorithm.train is parent.train and algorithm.collect_rollouts is parent.collect_rollouts
        assert algorithm.integer_policy is policy and algorithm.policy_aliases["MlpPolicy"] is policy
        assert algorithm_for_policy(policy) is algorithm
    # The integer extras live in the mixin only: no algorithm redefines them
    extras = {"_sample_action", "_setup_model", "_store_transition", "_wrap_env", "predict", "learn", "load", "set_env"}
    for algorithm, _, _ in FAMILY.values():
        assert not extras & set(vars(algorithm)), algorithm
    assert algorithm_for_policy(SAC("MlpPolicy", "Pendulum-v1").policy_class) is None


@pytest.mark.parametrize("name", FAMILY)
def test_the_table_and_the_signature_name_the_parent(name):
    """One table (family.ALGORITHMS) and a signature that lists the integer parameters, then the parent's."""
    import inspect

    from sb3_intsac.family import ALGORITHMS

    algorithm, parent, policy = FAMILY[name]
    spec = ALGORITHMS[name]
    assert (spec.algorithm, spec.parent_class, spec.parent) == (algorithm, parent, parent.__name__.lower())
    assert spec.hyperparams_file.is_file() and spec.policy_aliases["MlpPolicy"] is policy
    parameters = inspect.signature(algorithm).parameters
    assert list(parameters)[:4] == ["policy", "env", "target_entropy_fraction", "categorical"]
    for parent_parameter in list(inspect.signature(parent).parameters.values())[2:]:
        ours = parameters[parent_parameter.name]  # every parameter of the parent, its default kept
        assert ours.kind is inspect.Parameter.KEYWORD_ONLY and ours.default == parent_parameter.default
    assert set(parameters) - set(inspect.signature(parent).parameters) == {"target_entropy_fraction", "categorical"}
    with pytest.raises(TypeError):  # positionally, the third argument is the integer one, never the parent's
        inspect.signature(algorithm).bind("MlpPolicy", None, 0.5, None, 3e-4)


@pytest.mark.parametrize("stock", [False, True])
@pytest.mark.parametrize("name", FAMILY)
def test_trains_on_the_grid_and_the_critic_sees_k_inputs(name, stock):
    model = make(name, stock=stock, ent_coef=0.05)
    model.learn(300)
    actions = model.replay_buffer.actions[: model.replay_buffer.pos, 0]
    assert len(actions) == 300
    assert on_grid(actions, [3, 3])  # warm-up and policy actions alike, from the first step
    assert len(np.unique(actions[:100], axis=0)) == 9  # warm-up covers the grid
    assert model._n_updates == 300 - model.learning_starts
    assert model.logger.name_to_value["train/critic_loss"] != 0
    # The critic sees K = 2 grid values, the action size of the continuous parent, not sum(n_k) = 6 one-hot entries
    assert critic_action_sizes(model) == {2}
    assert model.actor.logits.out_features == 6


@pytest.mark.parametrize("name", FAMILY)
def test_auto_entropy_target_is_the_positive_one(name):
    model = make(name, target_entropy_fraction=0.25)
    assert model.target_entropy == pytest.approx(0.25 * 2 * np.log(3))
    assert make(name, target_entropy=0.7).target_entropy == pytest.approx(0.7)


@pytest.mark.parametrize("name", FAMILY)
def test_predict_answers_in_the_envs_own_space(name):
    env = gym.make("CartPole-v1")
    model = INTEGER_ALGORITHMS[name]("MlpPolicy", env, **TINY, policy_kwargs=dict(NETS))
    model.learn(150)
    action, _ = model.predict(env.reset(seed=0)[0], deterministic=True)
    assert np.issubdtype(action.dtype, np.integer) and env.action_space.contains(int(action))
    # A MultiDiscrete with start offsets: the env receives its own integers, training and predict alike
    env = RecordActionEnv(spaces.MultiDiscrete([3, 4], start=[10, -1]))
    model = INTEGER_ALGORITHMS[name]("MlpPolicy", env, **TINY, policy_kwargs=dict(NETS))
    model.learn(150)  # RecordActionEnv asserts that every action it receives is in its space
    actions, _ = model.predict(np.zeros((5, 2), np.float32), deterministic=False)
    assert all(env.action_space.contains(a) for a in actions)


@pytest.mark.parametrize("name", FAMILY)
def test_refuses_what_has_no_meaning_for_integers(name):
    algorithm, _, policy = FAMILY[name]
    with pytest.raises(ValueError, match="action_noise"):
        algorithm("MlpPolicy", identity_env(), action_noise=NormalActionNoise(np.zeros(2), np.ones(2)))
    with pytest.raises(ValueError, match="gSDE"):
        algorithm("MlpPolicy", identity_env(), use_sde=True)
    other = IntegerSACPolicy if policy is not IntegerSACPolicy else IntegerTQCPolicy
    with pytest.raises(TypeError, match=policy.__name__):
        algorithm(other, identity_env())
    with pytest.raises(TypeError, match="log_std_init"):
        algorithm("MlpPolicy", identity_env(), policy_kwargs=dict(log_std_init=-3))
    with pytest.raises(ValueError, match="n_bins"):
        algorithm("MlpPolicy", "Pendulum-v1")  # a Box needs its grid


def test_crossq_actor_has_crossqs_batch_renorm_layers():
    model = make("intcrossq")
    layers = [m for m in model.actor.latent_pi if isinstance(m, BatchRenorm1d)]
    # BatchRenorm before each linear layer and after the last activation, as CrossQ's Gaussian actor
    assert len(layers) == 2 and layers[0].num_features == 6 and layers[1].num_features == 32
    model.actor.set_bn_training_mode(True)
    assert all(layer.training for layer in layers)
    model.actor.set_bn_training_mode(False)
    assert not any(layer.training for layer in layers)
    model.learn(200)  # CrossQ's train() switches them around each forward pass; running statistics move
    assert layers[0].steps > 0 and not th.allclose(layers[0].ra_mean, th.zeros(6))
    without = make("intcrossq", policy_kwargs=dict(NETS, batch_norm=False))
    assert not any(isinstance(m, BatchRenorm1d) for m in without.actor.modules())


@pytest.mark.parametrize("name, mixed_policy", [("inttqc", MixedTQCPolicy), ("intcrossq", MixedCrossQPolicy)])
def test_mixed_actions(name, mixed_policy):
    space = spaces.Tuple((spaces.Discrete(3), spaces.Box(-2.0, 2.0, (1,), np.float32)))

    class MixedEnv(gym.Env):
        observation_space = spaces.Box(-1, 1, (2,), np.float32)
        action_space = space

        def reset(self, *, seed=None, options=None):
            super().reset(seed=seed)
            return np.zeros(2, np.float32), {}

        def step(self, action):
            assert self.action_space.contains(action), action
            return np.zeros(2, np.float32), -abs(float(action[1][0])), False, True, {}

    model = INTEGER_ALGORITHMS[name]("MlpPolicy", MixedEnv(), **TINY, policy_kwargs=dict(NETS))
    assert type(model.policy) is mixed_policy
    model.learn(200)
    actions = model.replay_buffer.actions[:200, 0]
    assert on_grid(actions[:, :1], [3]) and len(np.unique(actions[:, 1])) > 100  # integers on the grid, floats not
    assert critic_action_sizes(model) == {2}
    action, _ = model.predict(np.zeros(2, np.float32))
    assert space.contains(action)
    assert model.target_entropy == pytest.approx(0.1 * np.log(3) - 1)


@pytest.mark.parametrize("name", FAMILY)
def test_save_load_in_a_fresh_process(name, tmp_path):
    model = make(name)
    model.learn(200)
    model.observation_space.seed(1)
    obs = np.stack([model.observation_space.sample() for _ in range(50)])
    before, _ = model.predict(obs, deterministic=True)
    model.save(tmp_path / "model.zip")
    np.save(tmp_path / "obs.npy", obs)
    cls = type(model)
    script = (
        "import sys, numpy as np\n"
        f"from sb3_intsac import {cls.__name__} as cls\n"
        "model = cls.load(sys.argv[1])\n"
        "np.save(sys.argv[3], model.predict(np.load(sys.argv[2]), deterministic=True)[0])\n"
    )
    result = subprocess.run(
        [sys.executable, "-c", script, str(tmp_path / "model.zip"), str(tmp_path / "obs.npy"), str(tmp_path / "after.npy")],
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert result.returncode == 0, result.stderr[-2000:]
    assert np.array_equal(np.load(tmp_path / "after.npy"), before)
    loaded = cls.load(tmp_path / "model.zip", env=identity_env())
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.num_timesteps == 300


@pytest.mark.slow
@pytest.mark.parametrize("name", ["inttqc", "intcrossq"])
def test_pendulum_d9_learns(name):
    """Pendulum-v1 with 9 torques, Pendulum's rl-zoo settings (learning rate 1e-3; CrossQ policy_delay 2) on
    [64, 64] networks and a fixed temperature: a swing-up controller (random: about -1200) within 6000 steps.

    Measured here before the threshold was set (the same settings, evaluated on 10 episodes; seeds 0, 1, 2,
    learning 4000 steps then 2000 more): at 6000 steps integer TQC -236, -159, -184 and integer CrossQ -168,
    -156, -278; at 4000 steps CrossQ's seed 0 was still at -858, so the budget is 6000.
    """
    extra = dict(policy_delay=2) if name == "intcrossq" else {}
    model = INTEGER_ALGORITHMS[name](
        "MlpPolicy",
        "Pendulum-v1",
        learning_rate=1e-3,
        ent_coef=0.05,
        seed=0,
        policy_kwargs=dict(n_bins=9, net_arch=[64, 64]),
        **extra,
    )
    model.learn(6000)
    eval_env = gym.make("Pendulum-v1")
    eval_env.reset(seed=1234)
    mean, _ = evaluate_policy(model, eval_env, n_eval_episodes=10, deterministic=True, warn=False)
    assert mean >= -400, f"mean evaluation return {mean:.1f}"


def test_stock_parents_take_the_integer_policies_on_a_discretized_box():
    for _, parent, policy in FAMILY.values():
        model = parent(policy, MultiDiscreteToBox(Discretize(gym.make("Pendulum-v1"), 5)), **TINY, policy_kwargs=dict(NETS))
        model.learn(150)
        assert on_grid(model.replay_buffer.actions[:150, 0], [5])

import gymnasium as gym
import numpy as np
import pytest
from conftest import RecordActionEnv, assert_only_the_box_range_warning
from gymnasium import spaces
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env
from stable_baselines3.common.env_util import make_vec_env

from sb3_intsac import Discretize, IntegerBox, MultiDiscreteToBox, VecMultiDiscreteToBox
from sb3_intsac.spaces import as_integers, grid_index, grid_value

INTEGER_SPACES = [
    spaces.Discrete(5),
    spaces.Discrete(3, start=-1),
    spaces.MultiDiscrete([2, 33, 5]),
    spaces.MultiDiscrete([4, 4], start=[1, -2]),
]


WRAPPED_ENVS = {
    "cartpole": lambda: MultiDiscreteToBox(gym.make("CartPole-v1")),
    "pendulum-d9": lambda: Discretize(gym.make("Pendulum-v1"), 9),
    "pendulum-d17-box": lambda: MultiDiscreteToBox(Discretize(gym.make("Pendulum-v1"), 17)),
    "multidiscrete": lambda: MultiDiscreteToBox(RecordActionEnv(spaces.MultiDiscrete([2, 33, 5]))),
}


@pytest.mark.parametrize("name", list(WRAPPED_ENVS))
def test_check_env(name):
    env = WRAPPED_ENVS[name]()
    gym_check_env(env, skip_render_check=True)
    assert_only_the_box_range_warning(lambda: sb3_check_env(env, warn=True))


@pytest.mark.parametrize("space", INTEGER_SPACES, ids=str)
def test_round_trip_is_exact(space):
    env = RecordActionEnv(space)
    wrapped = MultiDiscreteToBox(env)
    wrapped.reset(seed=0)
    for _ in range(50):
        original = space.sample()
        box_action = np.atleast_1d(original - space.start).astype(np.float32)
        assert wrapped.action_space.contains(box_action)
        wrapped.step(box_action)
        received = env.received[-1]
        assert np.array_equal(received, original) and type(received) is type(original) or received == original
        if isinstance(space, spaces.MultiDiscrete):
            assert received.dtype == space.dtype


@pytest.mark.parametrize("nvec", [[2], [9, 9], [2, 33, 5]])
def test_grid_maps_round_trip(nvec):
    nvec = np.array(nvec)
    a_int = np.stack([np.arange(max(nvec)) % n for n in nvec], axis=1)
    x = grid_value(a_int.astype(np.float32), nvec.astype(np.float32))
    assert x.dtype == np.float32 and x.min() >= -1 and x.max() <= 1
    assert np.array_equal(grid_index(x, nvec), a_int)
    # The same floats that SB3's scale_action makes of the integer box's values (bit for bit).
    box = IntegerBox(nvec)
    scaled = 2.0 * ((a_int.astype(np.float32) - box.low) / (box.high - box.low)) - 1.0
    assert np.array_equal(scaled, x)


def test_integer_box_samples_uniformly_on_grid():
    box = IntegerBox([2, 5, 33], seed=0)
    samples = np.array([box.sample() for _ in range(20_000)])
    assert samples.dtype == np.float32
    assert np.array_equal(samples, np.round(samples)) and all(box.contains(s) for s in samples[:100])
    for k, n in enumerate(box.nvec):
        counts = np.bincount(samples[:, k].astype(int), minlength=n)
        assert counts.size == n
        assert np.abs(counts / len(samples) - 1 / n).max() < 0.02
    assert not box.contains(np.array([0.5, 0, 0], np.float32))
    assert box == IntegerBox([2, 5, 33]) and box != IntegerBox([2, 5, 32])


@pytest.mark.parametrize(
    "bad",
    [
        np.array([0.5, 3, 1]),
        np.array([2, 3, 1]),
        np.array([-1, 0, 0]),
        np.array([np.nan, 0, 0]),
        np.array([0, 0]),
        np.array([[1, 2, 0]]),
    ],
)
def test_off_grid_actions_are_rejected(bad):
    env = MultiDiscreteToBox(RecordActionEnv(spaces.MultiDiscrete([2, 33, 5])))
    env.reset(seed=0)
    with pytest.raises(ValueError, match="not on the integer grid|shape"):
        env.step(bad.astype(np.float32))
    assert env.unwrapped.received == []


def test_float_rounding_is_tolerated_but_not_more():
    nvec = np.array([33])
    assert as_integers(np.array([7 + 3e-6]), nvec) == 7
    with pytest.raises(ValueError):
        as_integers(np.array([7.01]), nvec)


@pytest.mark.parametrize("n", [33, 10_000, 1_000_000])
def test_large_grids_read_float32_grid_values_and_refuse_off_grid_ones(n):
    nvec = np.array([n])
    a = np.random.default_rng(0).integers(0, n, size=(1000, 1))
    x = grid_value(a.astype(np.float32), nvec.astype(np.float32))  # what the actor hands on, in float32
    np.testing.assert_array_equal(grid_index(x, nvec), a)
    with pytest.raises(ValueError, match="not on the integer grid"):
        as_integers(np.array([2.4]), nvec)  # never rounded to 2, however large the grid


@pytest.mark.parametrize("n_bins", [2, 9, 17])
def test_discretize_endpoint_grid(n_bins):
    env = Discretize(gym.make("Pendulum-v1"), n_bins)
    box = env.env.action_space
    assert env.action_space == spaces.MultiDiscrete([n_bins])
    values = np.array([env.action(np.array([a]))[0] for a in range(n_bins)])
    expected = box.low[0] + np.arange(n_bins) * (box.high[0] - box.low[0]) / (n_bins - 1)
    assert values[0] == box.low[0] and values[-1] == box.high[0]
    np.testing.assert_allclose(values, expected, rtol=1e-6)
    with pytest.raises(ValueError, match="not in"):
        env.action(np.array([n_bins]))


def test_discretize_per_dimension_bins_and_bad_input():
    class Box3(RecordActionEnv):
        def __init__(self):
            super().__init__(spaces.Box(np.array([-1, 0, -5]), np.array([1, 10, 5]), dtype=np.float32))

    env = Discretize(Box3(), [3, 11, 2])
    np.testing.assert_allclose(env.action(np.array([1, 7, 1])), [0, 7, 5])
    with pytest.raises(ValueError, match="n >= 2"):
        Discretize(Box3(), 1)
    with pytest.raises(ValueError, match="entries"):
        Discretize(Box3(), [3, 3])
    with pytest.raises(ValueError, match="infinite"):
        Discretize(RecordActionEnv(spaces.Box(-np.inf, np.inf, (2,), np.float32)), 5)
    with pytest.raises(ValueError, match="high - low overflows float32 cannot be discretized"):
        Discretize(RecordActionEnv(spaces.Box(-3e38, 3e38, (2,), np.float32)), 5)
    with pytest.raises(TypeError, match="Box"):
        Discretize(gym.make("CartPole-v1"), 5)


@pytest.mark.parametrize(
    "space", [spaces.MultiBinary([2, 2]), spaces.Box(-1, 1, (2,)), spaces.MultiDiscrete([[2, 3], [4, 5]])], ids=str
)
def test_multidiscrete_to_box_rejects_other_spaces(space):  # a flat MultiBinary is switches (test_critics.py)
    with pytest.raises(TypeError):
        MultiDiscreteToBox(RecordActionEnv(space))


@pytest.mark.parametrize("env_id", ["CartPole-v1"])
def test_vec_wrapper_maps_batches(env_id):
    venv = VecMultiDiscreteToBox(make_vec_env(env_id, n_envs=3, seed=0))
    venv.reset()
    assert venv.action_space == IntegerBox([2])
    venv.step(np.array([[0.0], [1.0], [1.0]], np.float32))
    with pytest.raises(ValueError, match="not on the integer grid"):
        venv.step(np.array([[0.0], [0.4], [1.0]], np.float32))


def test_vec_wrapper_takes_the_envs_own_integer_actions_too():
    """Floats are IntegerBox actions; integers are the env's own actions (predict's), passed on after a check."""
    from stable_baselines3.common.vec_env import DummyVecEnv

    space = spaces.MultiDiscrete([3, 4], start=[10, -2])
    inner = RecordActionEnv(space)
    venv = VecMultiDiscreteToBox(DummyVecEnv([lambda: inner]))
    venv.reset()
    venv.step(np.array([[2.0, 0.0]], dtype=np.float32))  # box values: + start
    venv.step(np.array([[12, -2]], dtype=np.int64))  # own actions: as they are
    assert [a.tolist() for a in inner.received] == [[12, -2], [12, -2]]
    with pytest.raises(ValueError, match="not actions of the env's space"):
        venv.step(np.array([[2, 0]], dtype=np.int64))  # 2 is not in 10..12
    assert len(inner.received) == 2


def test_finite_horizon_observes_the_time_and_ends_in_a_terminal_state():
    from sb3_intsac import FiniteHorizon

    env, twin = FiniteHorizon(gym.make("Pendulum-v1")), gym.make("Pendulum-v1")
    assert env.observation_space.shape == (4,) and env.max_timesteps == 200
    obs, _ = env.reset(seed=0)
    twin_obs, _ = twin.reset(seed=0)
    assert obs[-1] == 0 and np.array_equal(obs[:3], twin_obs)
    env.action_space.seed(0)
    for t in range(1, 201):
        action = env.action_space.sample()
        obs, reward, terminated, truncated, _ = env.step(action)
        twin_obs, twin_reward, _, twin_truncated, _ = twin.step(action)
        assert obs[-1] == pytest.approx(t / 200) and np.array_equal(obs[:3], twin_obs) and reward == twin_reward
        # the time limit's end is the episode's terminal state; before it, neither
        assert (terminated, truncated) == ((True, False) if t == 200 else (False, False)) and twin_truncated == (t == 200)
    obs, _ = env.reset(seed=1)
    assert obs[-1] == 0  # the clock starts again
    gym_check_env(FiniteHorizon(gym.make("Pendulum-v1")), skip_render_check=True)


def test_finite_horizon_needs_a_time_limit():
    from sb3_intsac import FiniteHorizon

    with pytest.raises(ValueError, match="TimeLimit"):
        FiniteHorizon(gym.make("Pendulum-v1").unwrapped)


@pytest.mark.parametrize(
    "space, own, box",
    [
        (spaces.Discrete(3, start=1), 3, np.array([2.0])),
        (spaces.MultiDiscrete([3, 2], start=[1, 0]), np.array([3, 1]), np.array([2.0, 1.0])),
        (spaces.MultiBinary(3), np.array([1, 0, 1], np.int8), np.array([1.0, 0.0, 1.0])),
    ],
)
def test_multidiscrete_to_box_takes_the_envs_own_integer_actions(space, own, box):
    """An integer action is the env's own (IntegerSAC.predict's answer), a float one the IntegerBox's: both arrive
    as the same action, so evaluate_policy(model, model.get_env()) works."""
    env = MultiDiscreteToBox(RecordActionEnv(space))
    env.reset()
    env.step(np.asarray(own))
    env.step(box)
    first, second = env.unwrapped.received
    assert np.array_equal(first, second) and np.array_equal(first, own)
    with pytest.raises(ValueError, match="is not an action of the env's space"):
        env.step(np.zeros(np.shape(own), dtype=np.int64) - 1)


@pytest.mark.parametrize("env_id", ["CartPole-v1"])
def test_evaluate_policy_on_the_models_own_env(env_id):
    from stable_baselines3.common.evaluation import evaluate_policy

    from sb3_intsac import IntegerSAC

    model = IntegerSAC("MlpPolicy", env_id, learning_starts=10, batch_size=8, policy_kwargs=dict(net_arch=[8]))
    model.learn(20)
    mean, _ = evaluate_policy(model, model.get_env(), n_eval_episodes=2)
    assert 1 <= mean <= 500

"""DictNStepReplayBuffer: SB3's n-step returns, for Dict observations (what an env with action masks has)."""

import pickle

import numpy as np
import pytest
from gymnasium import spaces
from stable_baselines3.common.buffers import NStepReplayBuffer

from sb3_intsac.buffers import DictNStepReplayBuffer, end_stored_episodes

OBSERVATION = spaces.Box(-1, 1, (3,), np.float32)
MASKED = spaces.Dict({"observation": OBSERVATION, "action_mask": spaces.MultiBinary(4)})
ACTIONS = spaces.Box(-1, 1, (2,), np.float32)


def filled(n_steps: int, n_envs: int, size: int, added: int) -> tuple[NStepReplayBuffer, DictNStepReplayBuffer]:
    """The same transitions in SB3's buffer (flat observations) and in the Dict one (with a mask beside them)."""
    flat = NStepReplayBuffer(size, OBSERVATION, ACTIONS, n_envs=n_envs, n_steps=n_steps, gamma=0.9)
    keyed = DictNStepReplayBuffer(size, MASKED, ACTIONS, n_envs=n_envs, n_steps=n_steps, gamma=0.9)
    rng = np.random.default_rng(0)
    for _ in range(added):
        obs, next_obs = (rng.uniform(-1, 1, (n_envs, 3)).astype(np.float32) for _ in range(2))
        mask = rng.integers(0, 2, (n_envs, 4)).astype(np.int8)
        action = rng.uniform(-1, 1, (n_envs, 2)).astype(np.float32)
        reward = rng.normal(size=n_envs).astype(np.float32)
        done = rng.random(n_envs) < 0.2
        infos = [{"TimeLimit.truncated": bool(d and rng.random() < 0.5)} for d in done]
        flat.add(obs, next_obs, action, reward, done, infos)
        keyed.add(
            {"observation": obs, "action_mask": mask},
            {"observation": next_obs, "action_mask": 1 - mask},
            action,
            reward,
            done,
            infos,
        )
    return flat, keyed


@pytest.mark.parametrize("n_steps", [2, 3, 5])
# not full; full (20 rows of 2 envs) and wrapped around
@pytest.mark.parametrize("n_envs, size, added", [(1, 40, 25), (2, 40, 70)])
def test_the_samples_are_sb3s_n_step_samples(n_steps, n_envs, size, added):
    flat, keyed = filled(n_steps, n_envs, size, added)
    np.random.seed(1)
    expected = flat.sample(64)
    np.random.seed(1)
    got = keyed.sample(64)
    for name in ("actions", "rewards", "dones", "discounts"):
        np.testing.assert_array_equal(getattr(got, name).numpy(), getattr(expected, name).numpy(), err_msg=name)
    np.testing.assert_array_equal(got.observations["observation"].numpy(), expected.observations.numpy())
    np.testing.assert_array_equal(got.next_observations["observation"].numpy(), expected.next_observations.numpy())
    assert set(got.observations) == {"observation", "action_mask"} and got.observations["action_mask"].shape == (64, 4)
    # Returns of more than one reward are there (the test would pass for n_steps 1 otherwise)
    assert (expected.discounts.numpy() < 0.9 - 1e-6).any()


def test_the_buffer_pickles_with_its_n_step_settings():
    _, keyed = filled(3, 2, 40, 30)
    loaded = pickle.loads(pickle.dumps(keyed))
    assert isinstance(loaded, DictNStepReplayBuffer) and loaded.n_steps == 3 and loaded.size() == keyed.size() == 20
    np.random.seed(2)
    before = keyed.sample(16)
    np.random.seed(2)
    after = loaded.sample(16)
    np.testing.assert_array_equal(before.rewards.numpy(), after.rewards.numpy())
    np.testing.assert_array_equal(
        before.next_observations["action_mask"].numpy(), after.next_observations["action_mask"].numpy()
    )


@pytest.mark.parametrize("masked", [False, True], ids=["flat", "dict"])
def test_an_n_step_return_does_not_run_across_a_resume(masked):
    """After a resume the next transition starts a new episode: the last one stored before is where returns end."""
    space = MASKED if masked else OBSERVATION
    buffer = (DictNStepReplayBuffer if masked else NStepReplayBuffer)(20, space, ACTIONS, n_steps=2, gamma=0.9)

    def add(step: int, done: bool = False) -> None:
        obs = np.full((1, 3), step, np.float32)
        observation = {"observation": obs, "action_mask": np.ones((1, 4), np.int8)} if masked else obs
        buffer.add(observation, observation, np.zeros((1, 2), np.float32), np.array([float(step)]), np.array([done]), [{}])

    def target(index: int) -> tuple[float, float]:
        sample = buffer._get_samples(np.array([index]))
        return float(sample.rewards[0, 0]), float(sample.discounts[0, 0])

    add(1), add(2, done=True), add(3)  # a terminal, then a step of an episode in flight at the checkpoint
    end_stored_episodes(buffer)
    add(10), add(11)  # the resumed run's new episode
    assert target(2) == pytest.approx((3.0, 0.9))  # its own reward, bootstrapped from its own next observation
    assert target(1) == pytest.approx((2.0, 0.9)) and bool(buffer.dones[1, 0])  # a terminal stays one
    assert target(0) == pytest.approx((1 + 0.9 * 2, 0.81))  # returns within an episode are untouched
    assert target(3) == pytest.approx((10 + 0.9 * 11, 0.81))

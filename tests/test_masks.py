"""Invalid-action masks: a masked integer is never sampled, stored or predicted; the law is renormalized."""

import re
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from sb3_contrib.common.wrappers import ActionMasker
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import DummyVecEnv

from sb3_intsac import IntegerCrossQ, IntegerDistribution, IntegerSAC, IntegerTQC
from sb3_intsac.buffers import DictNStepReplayBuffer
from sb3_intsac.crossq import CatDict, CrossQDictReplayBuffer, IntegerCrossQMultiInputPolicy
from sb3_intsac.masks import MASK_KEY, ActionMaskObservation, check_mask
from sb3_intsac.spaces import grid_index

NVEC = np.array([4, 3])
TINY = dict(learning_starts=200, batch_size=64, buffer_size=5000, seed=0, policy_kwargs=dict(net_arch=[32]))


class MaskedBandit(gym.Env):
    """
    One-step episodes, actions MultiDiscrete([4, 3]). Dimension 0: integer 3 pays 1 but is feasible only when the
    observation's flag is 1 (half of the states); integer 2 pays 0.5; the others 0. Dimension 1: integer 0 is never
    feasible, integer 2 pays 0.2. The env refuses an infeasible action.
    """

    observation_space = spaces.Box(0, 1, (2,), np.float32)
    action_space = spaces.MultiDiscrete(NVEC)

    def __init__(self, all_masked_dimension: int | None = None):
        self.all_masked_dimension = all_masked_dimension
        self.flag = 0

    def _observation(self):
        self.flag = int(self.np_random.integers(0, 2))
        return np.array([self.flag, 1 - self.flag], np.float32)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return self._observation(), {}

    def action_masks(self) -> np.ndarray:
        mask = np.ones(NVEC.sum(), bool)
        mask[3] = bool(self.flag)  # dimension 0, integer 3
        mask[4] = False  # dimension 1, integer 0
        if self.all_masked_dimension is not None:
            start = NVEC[: self.all_masked_dimension].sum()
            mask[start : start + NVEC[self.all_masked_dimension]] = False
        return mask

    def step(self, action):
        feasible = self.action_masks()
        assert feasible[action[0]] and feasible[NVEC[0] + action[1]], f"infeasible action {action}"
        reward = {3: 1.0, 2: 0.5}.get(int(action[0]), 0.0) + (0.2 if action[1] == 2 else 0.0)
        return self._observation(), reward, True, False, {}


def feasible(mask: np.ndarray, actions: np.ndarray) -> bool:
    """Whether every integer action (batch, K) is allowed by its flat mask (batch, sum(n_k))."""
    offsets = np.cumsum([0, *NVEC[:-1]])
    return bool(np.take_along_axis(mask.astype(bool), actions + offsets, axis=1).all())


@pytest.mark.parametrize("algorithm", [IntegerSAC, IntegerTQC, IntegerCrossQ])
def test_a_masked_integer_is_never_sampled_stored_or_predicted(algorithm):
    model = algorithm("MlpPolicy", MaskedBandit(), **TINY)  # the env asserts each action it receives is feasible
    assert isinstance(model.observation_space, spaces.Dict) and MASK_KEY in model.observation_space.spaces
    model.learn(600)
    buffer = model.replay_buffer
    masks = buffer.observations[MASK_KEY][: buffer.pos, 0]
    stored = grid_index(buffer.actions[: buffer.pos, 0], NVEC)
    assert feasible(masks, stored)  # warm-up (the first 200) and policy actions alike
    assert (stored[:, 1] != 0).all() and len(np.unique(stored[:200], axis=0)) > 5
    # predict, deterministic and stochastic, with the mask given as sb3-contrib's MaskablePPO takes it
    rng = np.random.default_rng(0)
    flags = rng.integers(0, 2, 300)
    obs = np.stack([flags, 1 - flags], 1).astype(np.float32)
    mask = np.ones((300, NVEC.sum()), bool)
    mask[:, 3], mask[:, 4] = flags.astype(bool), False
    mask[::3, 0] = mask[1::3, 1] = False  # more masked integers than training ever saw
    for deterministic in (True, False):
        actions, _ = model.predict(obs, deterministic=deterministic, action_masks=mask)
        assert feasible(mask, actions)


@pytest.mark.parametrize("algorithm", [IntegerSAC, IntegerTQC])
def test_n_step_returns_with_masks(algorithm, tmp_path, recwarn):
    """Masks make the observation a Dict, for which SB3 has no n-step buffer: the model gets the project's."""
    model = algorithm("MlpPolicy", MaskedBandit(), n_steps=3, **TINY)
    assert type(model.replay_buffer) is DictNStepReplayBuffer and model.replay_buffer.n_steps == 3
    model.learn(300)
    samples = model.replay_buffer.sample(32)
    assert MASK_KEY in samples.next_observations
    np.testing.assert_allclose(samples.discounts.numpy(), model.gamma)  # one-step episodes: one reward each
    model.save(tmp_path / "model.zip")
    loaded = algorithm.load(tmp_path / "model.zip", env=MaskedBandit())
    assert type(loaded.replay_buffer) is DictNStepReplayBuffer and loaded.replay_buffer.n_steps == 3
    loaded.learn(50, reset_num_timesteps=False)
    assert not [w for w in recwarn if "is ignored because a custom" in str(w.message)]  # SB3's, of its own class


def test_n_step_returns_with_masks_are_refused_where_not_supported():
    with pytest.raises(ValueError, match=r"IntegerCrossQ: n-step returns \(n_steps=3\) with Dict observations"):
        IntegerCrossQ("MlpPolicy", MaskedBandit(), n_steps=3, **TINY)


def test_warm_up_is_uniform_among_the_feasible_integers():
    model = IntegerSAC("MlpPolicy", MaskedBandit(), **{**TINY, "learning_starts": 3000, "buffer_size": 3000})
    with pytest.warns(UserWarning, match="no gradient step"):  # warm-up only, on purpose
        model.learn(3000)
    stored = grid_index(model.replay_buffer.actions[:3000, 0], NVEC)
    flags = model.replay_buffer.observations[MASK_KEY][:3000, 0, 3].astype(bool)
    for flag, values in ((True, [0, 1, 2, 3]), (False, [0, 1, 2])):
        counts = np.bincount(stored[flags == flag, 0], minlength=4)[values]
        assert np.abs(counts / counts.sum() - 1 / len(values)).max() < 0.05
    assert np.array_equal(np.unique(stored[:, 1]), [1, 2])


def test_log_prob_and_entropy_are_those_of_the_renormalized_law():
    dist = IntegerDistribution(NVEC)
    th.manual_seed(0)
    logits = th.randn(5, NVEC.sum())
    mask = th.ones(5, NVEC.sum(), dtype=th.bool)
    mask[:, 1] = mask[:, 4] = False
    mask[2, :3] = False  # only integer 3 left in dimension 0
    dist.proba_distribution(logits, mask)
    direct_log_prob, direct_entropy = th.zeros(5), th.zeros(5)
    index = th.tensor([[0, 1], [2, 2], [3, 1], [3, 2], [0, 1]])
    for k, (start, n) in enumerate(((0, 4), (4, 3))):
        block = logits[:, start : start + n].masked_fill(~mask[:, start : start + n], -th.inf)
        log_p = th.log_softmax(block, dim=-1)
        direct_log_prob += log_p.gather(1, index[:, k : k + 1]).squeeze(1)
        direct_entropy -= th.where(th.isfinite(log_p), log_p.exp() * log_p, 0.0).sum(1)
    assert th.allclose(dist.index_log_prob(index), direct_log_prob, atol=1e-5)
    assert th.allclose(dist.entropy(), direct_entropy, atol=1e-5)
    samples = dist.proba_distribution(logits[3:4].expand(4000, -1), mask[3:4].expand(4000, -1)).sample()
    assert len(th.unique(samples[:, 0])) == 3  # dimension 0: integers 0, 2, 3 drawn
    assert not th.isclose(samples[:, 0], th.tensor(-1 / 3)).any()  # and integer 1 (masked, -1/3) never
    _, log_prob = dist.log_prob_from_params(logits, mask)
    assert th.isfinite(log_prob).all() and (log_prob > -50).all()


@pytest.mark.slow
@pytest.mark.parametrize(
    "algorithm, kwargs, steps",
    [(IntegerSAC, {}, 1500), (IntegerCrossQ, {"policy_delay": 1, "policy_kwargs": dict(net_arch=[64, 64])}, 3000)],
)
def test_a_bandit_whose_best_integer_is_infeasible_half_of_the_time_is_learned(algorithm, kwargs, steps):
    # CrossQ: an actor update per critic update, and batch renormalization in a trunk wider than one layer of 32;
    # at 1500 steps it settles dimension 1 (0.2 against 0) on 4 of seeds 0-5, at 3000 on all 6
    model = algorithm(
        "MlpPolicy", MaskedBandit(), ent_coef=0.02, learning_rate=3e-3, **{**TINY, "learning_starts": 100, **kwargs}
    )
    model.learn(steps)
    obs = np.array([[1, 0], [0, 1]], np.float32)
    mask = np.ones((2, NVEC.sum()), bool)
    mask[1, 3] = False
    mask[:, 4] = False
    actions, _ = model.predict(obs, deterministic=True, action_masks=mask)
    assert actions.tolist() == [[3, 2], [2, 2]]  # the best feasible integer of each state


def test_a_fully_masked_dimension_is_a_clear_error():
    with pytest.raises(ValueError, match="no feasible integer in dimension 1"):
        IntegerSAC("MlpPolicy", MaskedBandit(all_masked_dimension=1), **{**TINY, "learning_starts": 0}).learn(10)
    model = IntegerSAC("MlpPolicy", MaskedBandit(), **TINY)
    mask = np.ones(NVEC.sum(), bool)
    mask[:4] = False
    with pytest.raises(ValueError, match="dimension 0"):
        model.predict(np.zeros(2, np.float32), action_masks=mask)
    with pytest.raises(ValueError, match="shape"):
        check_mask(np.ones(6), NVEC, "here")
    with pytest.raises(ValueError, match="action_masks"):
        model.predict(np.zeros(2, np.float32))  # a masked model needs the mask
    with pytest.raises(ValueError, match="without masks"):
        IntegerSAC("MlpPolicy", "CartPole-v1").predict(np.zeros(4, np.float32), action_masks=np.ones(2, bool))


def test_the_auto_entropy_target_follows_the_feasible_sets(tmp_path):
    model = IntegerSAC("MlpPolicy", MaskedBandit(), target_entropy_fraction=0.5, **TINY)
    model.learn(300)
    masks = model.replay_buffer.observations[MASK_KEY][:300, 0].astype(bool)
    per_state = np.log(masks[:, :4].sum(1)) + np.log(masks[:, 4:].sum(1))
    # the mean over the states collected (the observation of each step: the buffer's, plus the last one)
    assert model.target_entropy == pytest.approx(0.5 * per_state.mean(), rel=0.02)
    assert model.target_entropy < 0.5 * np.log(NVEC).sum()
    # a saved and loaded model goes on following them
    model.save(tmp_path / "model.zip")
    loaded = IntegerSAC.load(tmp_path / "model.zip", env=MaskedBandit())
    assert loaded.target_entropy == model.target_entropy
    loaded.learn(100, reset_num_timesteps=False)
    assert loaded.target_entropy != model.target_entropy and loaded._feasible_entropy[1] > model._feasible_entropy[1]


def test_masks_through_sb3_contribs_action_masker_and_vec_envs(tmp_path):
    def masked_bandit():  # sb3-contrib's ActionMasker: the mask from a function of the env
        return ActionMasker(MaskedBandit(), lambda env: env.unwrapped.action_masks())

    vec = make_vec_env(masked_bandit, n_envs=2, seed=0, wrapper_class=ActionMaskObservation)
    model = IntegerSAC("MlpPolicy", vec, **TINY)
    model.learn(400)
    buffer = model.replay_buffer
    assert feasible(
        buffer.observations[MASK_KEY][: buffer.pos].reshape(-1, 7),
        grid_index(buffer.actions[: buffer.pos].reshape(-1, 2), NVEC),
    )
    # the mask is part of what the buffer saves
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    other = IntegerSAC("MlpPolicy", vec, **TINY)
    other.load_replay_buffer(tmp_path / "buffer.pkl")
    assert np.array_equal(other.replay_buffer.observations[MASK_KEY], buffer.observations[MASK_KEY])
    assert np.array_equal(other.replay_buffer.next_observations[MASK_KEY], buffer.next_observations[MASK_KEY])
    # a VecEnv built without the observation wrapper is refused: the final states' masks would be lost
    with pytest.raises(TypeError, match="ActionMaskObservation"):
        IntegerSAC("MlpPolicy", DummyVecEnv([masked_bandit]), **TINY)


def test_the_docs_example_runs():
    text = (Path(__file__).resolve().parent.parent / "docs" / "masks.md").read_text()
    code = text.split("```python\n", 1)[1].split("```", 1)[0]
    exec(compile(code, "docs/masks.md", "exec"), {})


MASKED_ENV_MODULE = '''
import gymnasium as gym
import numpy as np
from gymnasium import spaces


class Masked(gym.Env):
    """MultiDiscrete([4, 3]); integer 0 of each dimension is never feasible (the env refuses it)."""

    observation_space = spaces.Box(0, 1, (2,), np.float32)
    action_space = spaces.MultiDiscrete([4, 3])

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(2, np.float32), {}

    def action_masks(self):
        return np.array([0, 1, 1, 1, 0, 1, 1], bool)

    def step(self, action):
        assert action[0] != 0 and action[1] != 0, action
        return np.zeros(2, np.float32), float(action[0]), False, self.np_random.random() < 0.1, {}


gym.register("MaskedTest-v0", entry_point=Masked, max_episode_steps=20)
'''


@pytest.mark.parametrize("normalize", [False, True])
def test_the_launcher_trains_and_enjoys_a_masked_env(tmp_path, normalize):
    import os
    import pickle
    import subprocess
    import sys

    (tmp_path / "masked_test_env.py").write_text(MASKED_ENV_MODULE)
    env = {**os.environ, "PYTHONPATH": f"{tmp_path}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    common = ["--env", "MaskedTest-v0", "--gym-packages", "masked_test_env", "-f", "logs"]

    def run(module, *args):
        result = subprocess.run(
            [sys.executable, "-m", module, *args], cwd=tmp_path, env=env, capture_output=True, text=True, timeout=300
        )
        assert result.returncode == 0, result.stderr[-3000:]
        return result

    out = run(
        "sb3_intsac.train",
        "--algo",
        "intsac",
        *common,
        "-n",
        "300",
        "--eval-freq",
        "150",
        "--eval-episodes",
        "2",
        "-params",
        "learning_starts:100",
        "policy_kwargs:dict(net_arch=[16])",
        *(["normalize:True"] if normalize else []),
    )
    assert "MaskedTest-v0 has action masks: training with them" in out.stdout
    statistics = tmp_path / "logs" / "intsac" / "MaskedTest-v0_1" / "MaskedTest-v0" / "vecnormalize.pkl"
    assert statistics.exists() == normalize
    if normalize:  # the observation is normalized, the mask is not (VecNormalize refuses its MultiBinary)
        with open(statistics, "rb") as file:
            assert list(pickle.load(file).obs_rms) == ["observation"]
    # (the env asserted that no masked integer reached it, in training and in the evaluations)
    model = IntegerSAC.load(tmp_path / "logs" / "intsac" / "MaskedTest-v0_1" / "MaskedTest-v0.zip", buffer_size=1)
    assert MASK_KEY in model.observation_space.spaces
    actions, _ = model.predict(np.zeros((50, 2), np.float32), action_masks=np.array([[0, 1, 1, 1, 0, 1, 1]] * 50))
    assert (actions != 0).all()
    result = run("sb3_intsac.enjoy", "--algo", "intsac", *common, "--no-render", "-n", "60")
    assert "Mean reward" in result.stdout  # the env asserts that no masked integer reaches it


@pytest.mark.parametrize("algorithm", [IntegerSAC, IntegerCrossQ])
def test_onnx_export_takes_the_mask_as_a_second_input(tmp_path, algorithm):
    onnxruntime = pytest.importorskip("onnxruntime")
    from sb3_intsac.export import check_onnx, export_onnx

    model = algorithm("MlpPolicy", MaskedBandit(), **TINY)
    model.learn(300)
    path = export_onnx(model, tmp_path / "policy.onnx")
    report = check_onnx(path, model, n_observations=500)  # random masks: the graph's integers are predict's
    assert report["integer_mismatches"] == 0
    session = onnxruntime.InferenceSession(str(path))
    assert [i.name for i in session.get_inputs()] == ["observation", MASK_KEY]
    rng = np.random.default_rng(1)
    obs = rng.random((200, 2)).astype(np.float32)
    masks = rng.random((200, 7)) < 0.5
    masks[:, [0, 6]] = True  # a feasible integer in each dimension
    masks[0, :4] = False  # but none in dimension 0 of the first row
    index, action, valid = session.run(["index", "action", "valid"], {"observation": obs, MASK_KEY: masks})
    assert not valid[0] and (index[0] == -1).all() and valid[1:].all()
    assert feasible(masks[1:], action[1:])


def test_crossq_concatenates_masked_observations_key_by_key(tmp_path):
    """CrossQ's train() concatenates current and next observations with th.cat: its buffer's Dict samples take it."""
    a = CatDict(observation=th.zeros(2, 3), action_mask=th.ones(2, 7, dtype=th.bool))
    b = CatDict(observation=th.ones(1, 3), action_mask=th.zeros(1, 7, dtype=th.bool))
    joint = th.cat([a, b], dim=0)
    assert isinstance(joint, CatDict) and set(joint) == {"observation", "action_mask"}
    assert th.equal(joint["observation"], th.cat([a["observation"], b["observation"]]))
    assert th.equal(joint["action_mask"], th.cat([a["action_mask"], b["action_mask"]]))
    with pytest.raises(TypeError):
        th.stack([a, b])  # only th.cat is defined for it
    with pytest.raises(TypeError, match="same keys"):
        th.cat([a, CatDict(observation=th.ones(1, 3))])
    model = IntegerCrossQ("MlpPolicy", MaskedBandit(), **TINY)
    assert isinstance(model.policy, IntegerCrossQMultiInputPolicy)
    assert isinstance(model.replay_buffer, CrossQDictReplayBuffer)
    model.learn(300)
    model.save_replay_buffer(tmp_path / "buffer.pkl")
    model.save(tmp_path / "model.zip")
    loaded = IntegerCrossQ.load(tmp_path / "model.zip", env=MaskedBandit())
    loaded.load_replay_buffer(tmp_path / "buffer.pkl")
    assert isinstance(loaded.replay_buffer, CrossQDictReplayBuffer)
    assert np.array_equal(loaded.replay_buffer.observations[MASK_KEY], model.replay_buffer.observations[MASK_KEY])
    samples = loaded.replay_buffer.sample(8)
    assert isinstance(samples.observations, CatDict) and isinstance(samples.next_observations, CatDict)
    loaded.learn(50)  # the joint forward pass of the loaded model's train()


class MaskedSwitches(gym.Env):
    """Three switches (MultiBinary(3)); the mask is per switch [off, on]: switch 1 may not be on, switch 2 not off."""

    observation_space = spaces.Box(0, 1, (1,), np.float32)
    action_space = spaces.MultiBinary(3)

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        return np.zeros(1, np.float32), {}

    def action_masks(self) -> np.ndarray:
        return np.array([1, 1, 1, 0, 0, 1], bool)

    def step(self, action):
        assert self.action_space.contains(action) and action[1] == 0 and action[2] == 1, f"infeasible {action}"
        return np.zeros(1, np.float32), float(action[0]), True, False, {}


def test_multibinary_switches_with_masks():
    """A MultiBinary env's mask has two entries per switch; masked switch positions are never taken."""
    model = IntegerSAC("MlpPolicy", MaskedSwitches(), **{**TINY, "learning_starts": 50})
    model.learn(150)  # the env asserts each action it receives is feasible
    action, _ = model.predict({"observation": np.zeros(1, np.float32), MASK_KEY: np.array([1, 1, 1, 0, 0, 1])})
    assert action.dtype == np.int8 and action.tolist()[1:] == [0, 1]


def test_multidiscrete_to_box_warns_that_it_drops_the_envs_masks(recwarn):
    from sb3_intsac import MultiDiscreteToBox

    with pytest.warns(UserWarning, match="has action_masks\\(\\), which an algorithm given this wrapper never sees"):
        MultiDiscreteToBox(MaskedBandit())
    recwarn.clear()
    MultiDiscreteToBox(ActionMaskObservation(MaskedBandit()))  # the masks ride in the observation: no warning
    IntegerSAC("MlpPolicy", MaskedBandit(), **TINY)  # it wraps the env itself, masks first
    assert not [w for w in recwarn if "never sees" in str(w.message)]


@pytest.mark.parametrize("bad, shown", [(0.5, "[0.5]"), (-1, "[-1]"), (2, "[2]"), (np.nan, "[nan]")])
def test_a_mask_that_is_not_boolean_or_0_and_1_is_refused_everywhere(bad, shown):
    dtype = np.int8 if isinstance(bad, int) else np.float32
    mask = np.ones(NVEC.sum(), dtype)
    mask[3] = bad
    with pytest.raises(ValueError, match=f"must be boolean or 0 and 1 .* with values {re.escape(shown)}"):
        check_mask(mask, NVEC, "now")
    model = IntegerSAC("MlpPolicy", MaskedBandit(), **TINY)
    observation = np.array([1, 0], np.float32)
    with pytest.raises(ValueError, match="given to predict must be boolean or 0 and 1"):
        model.predict(observation, action_masks=mask)
    with pytest.raises(ValueError, match="in the observation given to predict must be boolean or 0 and 1"):
        model.predict({"observation": observation, MASK_KEY: mask})

    class OddMasks(MaskedBandit):
        def action_masks(self):
            return mask

    with pytest.raises(ValueError, match="must be boolean or 0 and 1"):
        IntegerSAC("MlpPolicy", OddMasks(), **{**TINY, "learning_starts": 5}).learn(10)
    assert check_mask(np.array([0, 1, 1, 1, 0, 1, 1], np.float32), NVEC, "now").dtype == bool  # 0/1 floats are fine


@pytest.mark.parametrize(
    "observations, masks, message",
    [
        (3, 2, "3 observations and 2 masks"),
        (3, 1, "3 observations and 1 masks"),
        (3, None, "3 observations and 1 masks"),
        (None, 2, "1 observations and 2 masks"),
    ],
)
def test_predict_wants_one_mask_per_observation(observations, masks, message):
    model = IntegerSAC("MlpPolicy", MaskedBandit(), **TINY)
    observation = np.ones((observations, 2) if observations else (2,), np.float32)
    mask = np.ones((masks, NVEC.sum()) if masks else (NVEC.sum(),), bool)
    with pytest.raises(ValueError, match=f"predict got {message}: give one mask per observation"):
        model.predict(observation, action_masks=mask)
    fitting = np.ones((observations, NVEC.sum()) if observations else (NVEC.sum(),), bool)
    actions, _ = model.predict(observation, action_masks=fitting)
    assert actions.shape == ((observations, 2) if observations else (2,))


@pytest.mark.parametrize("nvec", [[3], [2, 33, 5], [4, 1, 2]])
def test_mask_blocks_are_the_dimensions_of_a_flat_mask(nvec):
    from sb3_intsac.spaces import mask_blocks, mask_bounds

    flat = np.arange(sum(nvec))
    bounds = mask_bounds(nvec)
    assert bounds.tolist() == [0, *np.cumsum(nvec).tolist()] and bounds.dtype == np.int64
    blocks = mask_blocks(np.stack([flat, -flat]), nvec)  # a batch of two
    assert [block.shape for block in blocks] == [(2, n) for n in nvec]
    assert np.concatenate(blocks, axis=1).tolist() == [flat.tolist(), (-flat).tolist()]
    assert all(blocks[k][0, 0] == bounds[k] for k in range(len(nvec)))  # integer 0 of dimension k

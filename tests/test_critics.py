"""The critic's view of an integer action: ordinal grid values, categorical one-hots (sb3_intsac.critics)."""

import numpy as np
import pytest
import torch as th
from gymnasium import spaces
from stable_baselines3 import SAC
from stable_baselines3.common.envs import IdentityEnv, IdentityEnvMultiBinary, IdentityEnvMultiDiscrete

from sb3_intsac import IntegerCrossQ, IntegerSAC, IntegerSACPolicy, IntegerTQC, MultiDiscreteToBox
from sb3_intsac.common import DEFAULT_INITIAL_ENT_COEF
from sb3_intsac.critics import ActionEncoder, attach_one_hot
from sb3_intsac.spaces import IntegerBox, grid_value, integer_box, resolve_categorical
from tests.conftest import RecordActionEnv

ALGORITHMS = [IntegerSAC, IntegerTQC, IntegerCrossQ]


def first_layer(model) -> th.nn.Linear:
    """The critic's first linear layer (the one the action enters), whatever the algorithm's critic is."""
    return next(module for module in model.critic.modules() if isinstance(module, th.nn.Linear))


@pytest.mark.parametrize(
    "space, expected",
    [(spaces.Discrete(5), (0,)), (spaces.MultiDiscrete([3, 4]), ()), (spaces.MultiBinary(3), ())],
)
def test_space_default(space, expected):
    """A Discrete env's one dimension is an unordered choice; MultiDiscrete and MultiBinary stay ordinal."""
    assert integer_box(space).categorical == expected


@pytest.mark.parametrize(
    "categorical, expected",
    [(None, (1,)), (True, (0, 1, 2)), (False, ()), ([2, 0, 2], (0, 2)), (np.array([1]), (1,))],
)
def test_resolve_categorical(categorical, expected):
    assert resolve_categorical(categorical, 3, default=(1,)) == expected


@pytest.mark.parametrize(
    "categorical, match",
    [
        ([5], "dimension 5 is out of range"),
        ([-1], "dimension -1 is out of range"),
        ([4], "dimension 4 is a continuous dimension"),
        ([1.0], "not a whole number"),
        ("all", "True, False"),
    ],
)
def test_resolve_categorical_refuses(categorical, match):
    with pytest.raises(ValueError, match=match):
        resolve_categorical(categorical, 3, n_continuous=2)


def test_encoder_one_hot_of_stored_integers():
    """A buffer action's categorical dimensions become the one-hot of the stored integer; the rest pass as they are."""
    nvec = np.array([3, 4, 2])
    encoder = ActionEncoder(nvec, categorical=(1,), n_continuous=1)
    assert encoder.width == 2 + 4 + 1
    a_int = th.tensor([[0.0, 3.0, 1.0], [2.0, 0.0, 0.0], [1.0, 2.0, 1.0]])
    actions = th.cat([grid_value(a_int, th.tensor(nvec, dtype=th.float32)), th.tensor([[0.5], [-0.25], [0.0]])], 1)
    encoded = encoder(actions)
    assert encoded.shape == (3, 7)
    th.testing.assert_close(encoded[:, :2], actions[:, [0, 2]])  # the ordinal ones
    one_hot = encoded[:, 2:6]
    assert th.equal(one_hot.argmax(dim=1), a_int[:, 1].long()) and th.equal(one_hot.sum(dim=1), th.ones(3))
    th.testing.assert_close(encoded[:, 6], actions[:, 3])  # the continuous one


def test_encoder_keeps_the_actor_gradient():
    """The actor's own action carries its straight-through one-hot: dQ/dD reaches each logit of the dimension."""
    from sb3_intsac.distributions import IntegerDistribution

    nvec = [4, 3]
    dist = IntegerDistribution(nvec)
    logits = th.zeros(5, 7, requires_grad=True)
    actions, _ = dist.log_prob_from_params(logits)
    attach_one_hot(actions, dist.sampled_one_hot)
    encoder = ActionEncoder(nvec, categorical=(0,))
    encoded = encoder(actions)
    th.testing.assert_close(encoded[:, 1:5].detach().argmax(dim=1), dist.sampled_index[:, 0])
    weights = th.tensor([0.0, 1.0, 0.0, 0.0])  # a "critic" that likes integer 1 of dimension 0 (not an end)
    (encoded[:, 1:5] @ weights).sum().backward()
    grad = logits.grad[:, :4]
    assert bool((grad[:, 1] > 0).all()), grad  # pushed up: the ordinal input could only push towards an end
    assert th.allclose(logits.grad[:, 4:], th.zeros(5, 3))  # the ordinal dimension gets nothing from this critic


@pytest.mark.parametrize("algorithm", ALGORITHMS)
@pytest.mark.parametrize("categorical, width", [(None, 4), (False, 1), (True, 4)])
def test_critic_width_discrete(algorithm, categorical, width):
    """Discrete(4): categorical by default, 4 critic inputs; ordinal: 1, the paper's."""
    model = algorithm("MlpPolicy", IdentityEnv(4), policy_kwargs=dict(categorical=categorical, net_arch=[16]))
    assert first_layer(model).in_features == 4 + width
    if hasattr(model, "critic_target"):  # CrossQ has none
        target = next(module for module in model.critic_target.modules() if isinstance(module, th.nn.Linear))
        assert target.in_features == 4 + width
    model.learn(150)  # the parent's train() runs on the encoded input


@pytest.mark.parametrize("categorical, width", [(None, 2), ([1], 1 + 4), (True, 8)])
def test_critic_width_multidiscrete(categorical, width):
    """MultiDiscrete keeps the ordinal default; the chosen dimensions get their one-hot."""
    model = IntegerSAC("MlpPolicy", IdentityEnvMultiDiscrete(4), policy_kwargs=dict(categorical=categorical))
    assert first_layer(model).in_features == 8 + width


def test_ordinal_critic_is_the_parents():
    """No categorical dimension: SB3's own critic class and state_dict keys, untouched."""
    from stable_baselines3.sac.policies import ContinuousCritic

    ordinal = IntegerSAC("MlpPolicy", IdentityEnvMultiDiscrete(4))
    categorical = IntegerSAC("MlpPolicy", IdentityEnvMultiDiscrete(4), policy_kwargs=dict(categorical=True))
    assert type(ordinal.critic) is ContinuousCritic
    assert isinstance(categorical.critic, ContinuousCritic) and type(categorical.critic) is not ContinuousCritic
    assert ordinal.critic.state_dict().keys() == categorical.critic.state_dict().keys()


def test_stock_sac_on_discrete():
    """Stock SAC with the integer policy reads the Discrete env's categorical default off the IntegerBox."""
    model = SAC(IntegerSACPolicy, MultiDiscreteToBox(IdentityEnv(4)), learning_starts=0)
    assert model.policy.categorical == (0,)
    model.learn(100)


def test_mixed_categorical():
    """A mixed action: the integer entries may be categorical, never a continuous dimension."""
    space = spaces.Tuple([spaces.Discrete(3), spaces.Box(-1, 1, (2,), np.float32)])
    model = IntegerSAC(
        "MlpPolicy", RecordActionEnv(space), learning_starts=10, policy_kwargs=dict(categorical=[0], net_arch=[16])
    )
    assert first_layer(model).in_features == 2 + 3 + 2
    model.learn(60)
    with pytest.raises(ValueError, match="dimension 1 is a continuous dimension"):
        IntegerSAC("MlpPolicy", RecordActionEnv(space), policy_kwargs=dict(categorical=[1]))


def test_save_load_categorical(tmp_path):
    """The choice is saved with the policy; a load with another choice is refused, naming it."""
    model = IntegerSAC("MlpPolicy", IdentityEnvMultiDiscrete(4), learning_starts=10, policy_kwargs=dict(categorical=[0]))
    model.learn(50)
    model.save(tmp_path / "model.zip")
    loaded = IntegerSAC.load(tmp_path / "model.zip")
    assert loaded.policy.categorical == (0,)
    obs = th.as_tensor([[1, 2]])  # MultiDiscrete([4, 4]) observations, one-hot encoded by SB3's preprocessing
    th.testing.assert_close(loaded.critic(obs, th.zeros(1, 2))[0], model.critic(obs, th.zeros(1, 2))[0])
    with pytest.raises(ValueError, match=r"categorical"):
        IntegerSAC.load(tmp_path / "model.zip", policy_kwargs=dict(categorical=False))


@pytest.mark.parametrize("env", [IdentityEnvMultiBinary(3)])
def test_multibinary_end_to_end(env):
    """MultiBinary switches: K binary dimensions, predict in the env's own space and dtype."""
    model = IntegerSAC("MlpPolicy", env, learning_starts=20, policy_kwargs=dict(net_arch=[16]))
    assert isinstance(model.action_space, IntegerBox) and model.policy.nvec.tolist() == [2, 2, 2]
    model.learn(60)
    obs, _ = env.reset(seed=0)
    action, _ = model.predict(obs)
    assert action.dtype == env.action_space.dtype and env.action_space.contains(action)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_categorical_argument(algorithm):
    """``categorical=`` is the policy's choice, given once."""
    model = algorithm("MlpPolicy", IdentityEnvMultiDiscrete(4), categorical=[1], policy_kwargs=dict(net_arch=[16]))
    assert model.policy.categorical == (1,) and model.policy_kwargs["categorical"] == [1]
    with pytest.raises(ValueError, match="categorical=True and policy_kwargs categorical=False differ"):
        algorithm("MlpPolicy", IdentityEnvMultiDiscrete(4), categorical=True, policy_kwargs=dict(categorical=False))


@pytest.mark.parametrize(
    "ent_coef, start",
    [(None, DEFAULT_INITIAL_ENT_COEF), ("auto", DEFAULT_INITIAL_ENT_COEF), ("auto_1.0", 1.0), ("auto_0.5", 0.5)],
)
def test_temperature_start(ent_coef, start):
    """``ent_coef="auto"`` starts at the project's default; ``"auto_X"`` at X, as in SB3."""
    kwargs = {} if ent_coef is None else dict(ent_coef=ent_coef)
    model = IntegerSAC("MlpPolicy", IdentityEnv(4), policy_kwargs=dict(net_arch=[16]), **kwargs)
    assert th.exp(model.log_ent_coef).item() == pytest.approx(start)


def test_load_with_another_categorical_choice_is_refused(tmp_path):
    """``load(..., categorical=...)`` (what the launcher's -i passes) must match the critic's saved input."""
    IntegerSAC("MlpPolicy", IdentityEnvMultiDiscrete(4), categorical=[1]).save(tmp_path / "model.zip")
    assert IntegerSAC.load(tmp_path / "model.zip", categorical=[1]).policy.categorical == (1,)
    with pytest.raises(
        ValueError,
        match=r"categorical=True \(dimensions \[0, 1\]\).*trained with categorical "
        r"dimensions \[1\]",
    ):
        IntegerSAC.load(tmp_path / "model.zip", categorical=True)


@pytest.mark.parametrize("algorithm", ALGORITHMS)
def test_expectation_step_keeps_the_value_and_takes_the_exact_gradient(algorithm):
    """
    With ``categorical_expectation``, the critic's value of the actor's action is Q of the sample, and its gradient
    on a categorical dimension's logits is ``p_j (Q(s, a_{-k}, j) - sum_i p_i Q(s, a_{-k}, i))`` (per critic),
    while the ordinal dimension's straight-through gradient is the plain critic's.
    """
    env = MultiDiscreteToBox(IdentityEnvMultiDiscrete(4))
    kwargs = dict(policy_kwargs=dict(categorical=[0], categorical_expectation=True, net_arch=[16]), seed=0)
    model = algorithm("MlpPolicy", env, **kwargs)
    model.policy.set_training_mode(False)
    actor, critic, dist = model.actor, model.critic, model.actor.action_dist
    obs = model.policy.obs_to_tensor(np.array([[0, 1], [1, 2], [2, 3], [3, 0], [0, 0], [1, 1]]))[0]
    th.manual_seed(0)
    logits = actor.get_logits(obs).detach().requires_grad_(True)
    actions, _ = dist.log_prob_from_params(logits)
    surrogate = critic(obs, attach_one_hot(actions, dist.sampled_one_hot, dist.log_softmax))
    plain = critic(obs, attach_one_hot(actions.detach(), dist.sampled_one_hot.detach()))
    surrogate, plain = (
        th.stack(v).sum(0) if isinstance(v, tuple) else v.sum(dim=tuple(range(1, v.dim()))) for v in (surrogate, plain)
    )
    assert th.allclose(surrogate, plain)  # the forward value: Q of the sample
    (gradient,) = th.autograd.grad(surrogate.sum(), logits)
    # the exact expectation over dimension 0's four integers, dimension 1 held at its sample
    p = th.softmax(dist.block_logits(logits.detach())[:, 0], -1)  # (B, 4)
    q = []
    for j in range(4):
        one_hot = dist.sampled_one_hot.detach().clone()
        one_hot[:, 0] = 0.0
        one_hot[:, 0, j] = 1.0
        with th.no_grad():
            value = critic(obs, attach_one_hot(actions.detach().clone(), one_hot))
        q.append(th.stack(value).sum(0)[:, 0] if isinstance(value, tuple) else value.sum(dim=tuple(range(1, value.dim()))))
    q = th.stack(q, 1)  # (B, 4)
    expected = p * (q - (p * q).sum(1, keepdim=True))
    assert th.allclose(dist.block_logits(gradient)[:, 0], expected, atol=1e-5)
    # dimension 1 (ordinal): the straight-through gradient through its grid value, as without the expectation
    logits2 = logits.detach().clone().requires_grad_(True)
    th.manual_seed(0)
    actions2, _ = dist.log_prob_from_params(logits2)
    one_hot = dist.sampled_one_hot
    value = critic(obs, attach_one_hot(actions2, one_hot.detach()))
    value = th.stack(value).sum(0) if isinstance(value, tuple) else value.sum(dim=tuple(range(1, value.dim())))
    (straight,) = th.autograd.grad(value.sum(), logits2)
    assert th.allclose(dist.block_logits(gradient)[:, 1], dist.block_logits(straight)[:, 1], atol=1e-6)


def test_expectation_step_needs_a_categorical_dimension_and_is_saved(tmp_path):
    env = MultiDiscreteToBox(IdentityEnvMultiDiscrete(4))
    with pytest.raises(ValueError, match="categorical_expectation=True .* this policy has none"):
        IntegerSAC("MlpPolicy", env, policy_kwargs=dict(categorical=False, categorical_expectation=True))
    model = IntegerSAC("MlpPolicy", env, policy_kwargs=dict(categorical=True, categorical_expectation=True))
    model.save(tmp_path / "model")
    loaded = IntegerSAC.load(tmp_path / "model")
    assert loaded.policy.categorical_expectation and loaded.critic.action_encoder.expectation
    assert not IntegerSAC("MlpPolicy", env, policy_kwargs=dict(categorical=True)).critic.action_encoder.expectation

import numpy as np
import pytest
import torch as th
from scipy import stats

from sb3_intsac.distributions import IntegerDistribution
from sb3_intsac.spaces import grid_value

NVECS = [[9], [17, 17, 17], [2, 33, 5]]


def make(nvec, batch=4, seed=0, temperature=1.0):
    th.manual_seed(seed)
    dist = IntegerDistribution(nvec, gumbel_temperature=temperature)
    logits = th.randn(batch, int(np.sum(nvec)), requires_grad=True)
    return dist.proba_distribution(logits), logits


def repeated(nvec, n_samples, seed):
    """One random row of logits repeated ``n_samples`` times, set in a fresh distribution."""
    th.manual_seed(seed)
    dist = IntegerDistribution(nvec)
    logits = th.randn(1, int(np.sum(nvec))).repeat(n_samples, 1)
    return dist.proba_distribution(logits), logits


def grid_points(n):
    return grid_value(th.arange(n, dtype=th.float32), th.tensor(float(n)))


@pytest.mark.parametrize("nvec", NVECS)
def test_samples_exactly_on_grid(nvec):
    dist, _ = make(nvec, batch=2000)
    actions = dist.rsample()
    assert actions.shape == (2000, len(nvec))
    for k, n in enumerate(nvec):
        # Exact membership (==), not closeness: the forward pass must give grid values bit for bit.
        assert th.isin(actions[:, k], grid_points(n)).all()
    assert (actions.min(0).values == -1).all() and (actions.max(0).values == 1).all()


@pytest.mark.parametrize("nvec", NVECS)
def test_frequencies_match_softmax(nvec):
    """Chi-square test of the empirical frequencies of each dimension against softmax(logits)."""
    dist, logits = repeated(nvec, 40_000, seed=1)
    with th.no_grad():
        dist.rsample()
    index = dist.sampled_index.numpy()
    for k, (n, block) in enumerate(zip(nvec, th.split(logits[0], nvec))):
        probabilities = th.softmax(block.double(), 0).numpy()
        expected = probabilities / probabilities.sum() * len(index)
        observed = np.bincount(index[:, k], minlength=n)
        assert observed.size == n  # never a padding entry
        assert stats.chisquare(observed, expected).pvalue > 1e-3


@pytest.mark.parametrize("nvec", NVECS)
@pytest.mark.parametrize("temperature", [0.5, 1.0, 2.0])
def test_gradients_reach_logits(nvec, temperature):
    dist, logits = make(nvec, batch=64, temperature=temperature)
    actions, log_prob = dist.log_prob_from_params(logits)
    (actions * th.randn_like(actions)).sum().backward(retain_graph=True)
    grad = logits.grad
    assert th.isfinite(grad).all()
    for block in th.split(grad, nvec, dim=1):
        assert (block.abs().sum(1) > 0).all()  # every dimension of every sample gets a gradient
    logits.grad = None
    log_prob.sum().backward()
    assert th.isfinite(logits.grad).all() and logits.grad.abs().sum() > 0


def test_straight_through_gradient_is_softmax_gradient():
    """d<arange, D>/dlogits equals d<arange, softmax((logits + G) / T)>/dlogits for the same Gumbel noise."""
    n, temperature = 7, 0.7
    logits = th.randn(3, n, requires_grad=True)
    reference = logits.detach().clone().requires_grad_(True)
    th.manual_seed(5)
    IntegerDistribution([n], temperature).proba_distribution(logits).rsample().sum().backward()
    th.manual_seed(5)
    gumbel = -th.log(-th.log(th.rand(3, 1, n).clamp(min=th.finfo(th.float32).tiny)))
    soft = th.softmax((reference[:, None, :] + gumbel) / temperature, -1)
    grid_value((soft * th.arange(n)).sum(-1), th.tensor(float(n))).sum().backward()
    assert th.allclose(logits.grad, reference.grad, atol=1e-6)


@pytest.mark.parametrize("nvec", NVECS)
def test_log_prob_of_sample_and_of_given_actions(nvec):
    dist, logits = make(nvec, batch=256)
    actions, log_prob = dist.log_prob_from_params(logits)
    expected = sum(
        th.log_softmax(block, 1).gather(1, dist.sampled_index[:, k : k + 1]).squeeze(1)
        for k, block in enumerate(th.split(logits, nvec, dim=1))
    )
    assert th.allclose(log_prob, expected, atol=1e-6)
    assert th.allclose(dist.log_prob(actions), log_prob, atol=1e-6)
    with pytest.raises(ValueError, match="not on the integer grid"):
        dist.log_prob(actions + 0.01)


@pytest.mark.parametrize("nvec", NVECS)
def test_entropy_is_minus_expected_log_prob(nvec):
    dist, logits = repeated(nvec, 50_000, seed=2)
    with th.no_grad():
        _, log_prob = dist.log_prob_from_params(logits)
    entropy = dist.entropy()[0]
    assert abs(entropy + log_prob.mean()) < 4 * log_prob.std() / np.sqrt(len(log_prob)) + 1e-4
    uniform = IntegerDistribution(nvec).proba_distribution(th.zeros(1, int(np.sum(nvec))))
    assert th.allclose(uniform.entropy(), th.tensor(uniform.max_entropy), atol=1e-5)
    per_dimension = dist.entropy_per_dimension()
    assert per_dimension.shape == (50_000, len(nvec)) and th.allclose(per_dimension.sum(-1), dist.entropy())
    assert th.allclose(uniform.entropy_per_dimension()[0], th.log(th.tensor(nvec, dtype=th.float32)), atol=1e-5)


@pytest.mark.parametrize("nvec", NVECS)
def test_mode_is_argmax(nvec):
    dist, logits = make(nvec, batch=32)
    mode = dist.mode()
    for k, (n, block) in enumerate(zip(nvec, th.split(logits, nvec, dim=1))):
        assert th.equal(mode[:, k], grid_points(n)[block.argmax(1)])
    assert th.equal(dist.actions_from_params(logits, deterministic=True), mode)


@pytest.mark.parametrize("bad", [[], [1], [3, 0], [2.5], [[2, 3]]])
def test_bad_nvec(bad):
    with pytest.raises(ValueError, match="nvec|n >= 2"):
        IntegerDistribution(bad)


@pytest.mark.parametrize("temperature", [0, -1.0, float("nan")])
def test_bad_temperature(temperature):
    with pytest.raises(ValueError, match="gumbel_temperature"):
        IntegerDistribution([3], gumbel_temperature=temperature)


@pytest.mark.parametrize("value", [float("nan"), float("inf")])
def test_non_finite_logits(value):
    logits = th.zeros(2, 5)
    logits[1, 2] = value
    with pytest.raises(ValueError, match="non-finite logits"):
        IntegerDistribution([5]).proba_distribution(logits)


@pytest.mark.parametrize("nvec", NVECS)
@pytest.mark.parametrize("temperature", [0.5, 1.0])
def test_log_prob_gradient_follows_the_entropy(nvec, temperature):
    """The mean gradient of log pi(sample) points along grad(-H): SAC's entropy term reaches the actor.

    (Differentiating log_softmax at fixed integers alone gives a zero-mean gradient and the entropy collapses.)
    """
    th.manual_seed(0)
    base = th.randn(1, int(np.sum(nvec))) * 1.5
    logits = base.repeat(20_000, 1).requires_grad_(True)
    _, log_prob = IntegerDistribution(nvec, temperature).log_prob_from_params(logits)
    log_prob.mean().backward()
    reference = base.clone().requires_grad_(True)
    (-IntegerDistribution(nvec).proba_distribution(reference).entropy().sum()).backward()
    cosine = th.nn.functional.cosine_similarity(logits.grad.sum(0), reference.grad[0], dim=0)
    assert cosine > 0.9


@pytest.mark.parametrize("nvec", NVECS)
@pytest.mark.parametrize("masked", [False, True])
def test_the_sample_is_the_gumbel_max_of_its_random_numbers_with_and_without_gradient(nvec, masked):
    """The integers are argmax(logits + G) of one uniform per logit, the first of ties, with or without a gradient
    (no gradient: no straight-through softmax, the log-probability read off by index, the same value)."""
    batch, flat = 64, int(np.sum(nvec))
    generator = th.Generator().manual_seed(3)
    logits = th.randn(batch, flat, generator=generator) * 2
    mask = None
    if masked:  # about a third of the integers infeasible, the first of each dimension always feasible
        mask = th.rand(batch, flat, generator=generator) > 0.3
        mask[:, np.cumsum([0, *nvec[:-1]])] = True
    dist = IntegerDistribution(nvec)
    th.manual_seed(7)
    actions, log_prob = dist.log_prob_from_params(logits.clone().requires_grad_(True), mask)
    th.manual_seed(7)
    with th.no_grad():
        no_grad_actions, no_grad_log_prob = dist.log_prob_from_params(logits, mask)
    th.manual_seed(7)
    gumbel = -th.log(-th.log(th.rand_like(dist.logits).clamp(min=th.finfo(th.float32).tiny)))
    index = (dist.logits + gumbel).argmax(-1)
    assert th.equal(dist.sampled_index, index) and th.equal(actions, no_grad_actions)
    assert th.equal(actions.detach(), grid_value(index.float(), dist.n))
    assert th.allclose(log_prob, no_grad_log_prob, atol=1e-5) and th.allclose(no_grad_log_prob, dist.index_log_prob(index))
    if mask is not None:
        assert dist.block_logits(mask.float()).gather(-1, index.unsqueeze(-1)).all()  # never an infeasible integer

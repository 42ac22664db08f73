"""Gumbel-Rao: the law of the conditional Gumbel noise; the same forward sample and mean gradient, less variance."""

import numpy as np
import pytest
import torch as th
from scipy import stats

from sb3_intsac.distributions import IntegerDistribution
from sb3_intsac.spaces import grid_value


def unconditional_gumbel(shape, generator=None):
    return -th.log(-th.log(th.rand(shape, generator=generator).clamp(min=th.finfo(th.float32).tiny)))


BLOCKS = {2: [0.5, -1.0], 5: [0.3, 1.2, -0.4, 0.0, -2.0]}


@pytest.mark.parametrize("nvec, dim, integer", [([5], 0, 1), ([5], 0, 3), ([2, 5], 0, 1), ([2, 5], 1, 2)])
def test_conditional_gumbel_has_the_law_given_the_argmax(nvec, dim, integer):
    """Conditional draws against unconditional draws kept by rejection (argmax = integer): two-sample KS tests."""
    th.manual_seed(0)
    logits = th.tensor([value for n in nvec for value in BLOCKS[n]])
    dist = IntegerDistribution(nvec).proba_distribution(logits[None, :])
    block = dist.logits[0, dim, : nvec[dim]]
    # Rejection: unconditional Gumbels whose argmax is the integer.
    gumbel = unconditional_gumbel((400_000, nvec[dim]))
    kept = gumbel[(block + gumbel).argmax(-1) == integer]
    assert len(kept) > 20_000
    # Conditional: the same number of draws given the integer (every dimension gets one; look at `dim`).
    index = th.zeros(1, len(nvec), dtype=th.long)
    index[0, dim] = integer
    conditional = dist.conditional_gumbel(index, len(kept))[:, 0, dim, : nvec[dim]]
    assert th.equal((block + conditional).argmax(-1), th.full((len(kept),), integer))  # always the sampled integer
    for j in range(nvec[dim]):
        assert stats.ks_2samp(conditional[:, j].numpy(), kept[:, j].numpy()).pvalue > 1e-3, f"entry {j}"
    # The maximum of logits + G is Gumbel(logsumexp(logits)) whatever the argmax.
    maximum = (block + conditional).max(-1).values.double().numpy()
    assert stats.kstest(maximum, stats.gumbel_r(loc=float(th.logsumexp(block.double(), 0))).cdf).pvalue > 1e-3
    if len(nvec) == 2 and nvec[dim] < max(nvec):  # padding entries carry no noise
        assert th.equal(dist.conditional_gumbel(index, 3)[:, 0, dim, nvec[dim] :], th.zeros(3, max(nvec) - nvec[dim]))


def test_conditional_gumbel_of_an_unlikely_integer():
    """Given an integer of probability ~1e-6 the noise still puts it on top, with finite values."""
    dist = IntegerDistribution([4]).proba_distribution(th.tensor([[8.0, -6.0, 0.0, 1.0]]))
    conditional = dist.conditional_gumbel(th.tensor([[1]]), 10_000)
    assert th.isfinite(conditional).all()
    assert ((dist.logits + conditional).argmax(-1) == 1).all()


@pytest.mark.parametrize("nvec", [[9], [2, 33, 5]])
def test_same_forward_sample_and_random_stream_as_stgs(nvec):
    logits = th.randn(64, sum(nvec), generator=th.Generator().manual_seed(0))
    weights = th.arange(1.0, len(nvec) + 1)
    results = []
    for samples in (1, 8):
        dist = IntegerDistribution(nvec, gumbel_rao_samples=samples)
        th.manual_seed(1)
        with th.no_grad():  # no gradient wanted: no conditional draws, the random stream is STGS's
            no_grad_actions = dist.actions_from_params(logits)
        no_grad_next = th.rand(3)
        th.manual_seed(1)
        leaf = logits.clone().requires_grad_(True)
        actions, log_prob = dist.log_prob_from_params(leaf)
        (actions * weights).sum().backward()
        assert th.isfinite(leaf.grad).all() and (leaf.grad != 0).any()
        results.append((actions.detach(), log_prob.detach(), no_grad_actions, no_grad_next, th.rand(3), leaf.grad))
    stgs, rao = results
    for name, a, b in zip(["actions", "log_prob", "no-grad actions", "stream after no-grad"], stgs, rao):
        assert th.equal(a, b), name
    assert th.equal(stgs[0], stgs[2])  # the same draw with and without gradient
    assert not th.equal(stgs[4], rao[4])  # the R - 1 conditional draws used random numbers (backward case only)
    assert not th.allclose(stgs[5], rao[5])  # and changed the gradient


def gradient_samples(logits, samples, objective, n, temperature, seed):
    """n independent gradient estimates of objective(x) with respect to the logits, one per row."""
    th.manual_seed(seed)
    leaf = logits.repeat(n, 1).requires_grad_(True)
    dist = IntegerDistribution([logits.shape[-1]], temperature, gumbel_rao_samples=samples)
    objective(dist.actions_from_params(leaf)).sum().backward()
    return leaf.grad.double()


@pytest.mark.parametrize("temperature, max_ratio", [(0.5, 0.6), (1.0, 0.8)])
def test_gumbel_rao_lowers_the_variance_at_the_same_mean(temperature, max_ratio):
    """
    Toy objective f(x) = (x - 0.3)^2 of one integer with 9 values on the grid of [-1, 1].

    Known gradient of E[f] = sum_j p_j f(x_j): d/dlogits_j = p_j (f(x_j) - E[f]). STGS and Gumbel-Rao have the
    same (biased) mean, Gumbel-Rao the smaller variance and so the smaller mean squared error to the known gradient.
    """
    n_values, n = 9, 20_000
    logits = th.tensor([[0.2, -0.5, 1.0, 0.3, -1.2, 0.8, 0.0, -0.3, 0.5]])

    def objective(x):
        return ((x - 0.3) ** 2).sum(-1)

    p = th.softmax(logits[0].double(), 0)
    f = objective(grid_value(th.arange(n_values, dtype=th.float64), th.tensor(float(n_values)))[:, None])
    known = p * (f - (p * f).sum())

    stgs = gradient_samples(logits, 1, objective, n, temperature, seed=1)
    rao = gradient_samples(logits, 10, objective, n, temperature, seed=2)
    standard_error = ((stgs.var(0) + rao.var(0)) / n).sqrt()
    assert ((stgs.mean(0) - rao.mean(0)).abs() < 4 * standard_error + 1e-6).all()
    variance_ratio = float(rao.var(0).sum() / stgs.var(0).sum())
    assert variance_ratio < max_ratio, variance_ratio
    # More draws, less variance (down to the variance of E[gradient | integer]).
    rao_2 = gradient_samples(logits, 2, objective, n, temperature, seed=3)
    assert variance_ratio < float(rao_2.var(0).sum() / stgs.var(0).sum()) < 1
    mse_stgs = float(((stgs - known) ** 2).sum(1).mean())
    mse_rao = float(((rao - known) ** 2).sum(1).mean())
    assert mse_rao < mse_stgs
    # Both point the way of the known gradient.
    cosine = th.nn.functional.cosine_similarity(rao.mean(0), known, dim=0)
    assert cosine > 0.8, float(cosine)


@pytest.mark.parametrize("bad", [0, -1, 2.5, True, float("nan")])
def test_bad_gumbel_rao_samples(bad):
    with pytest.raises(ValueError, match="gumbel_rao_samples"):
        IntegerDistribution([3], gumbel_rao_samples=bad)


def test_integer_sac_trains_with_gumbel_rao_and_saves_it(tmp_path):
    from stable_baselines3.common.envs import IdentityEnvMultiDiscrete

    from sb3_intsac import IntegerSAC

    def run(**policy_kwargs):
        env = IdentityEnvMultiDiscrete(dim=3, ep_length=20)
        env.action_space.seed(0)
        model = IntegerSAC(
            "MlpPolicy",
            env,
            learning_starts=50,
            batch_size=32,
            buffer_size=500,
            seed=0,
            policy_kwargs=dict(net_arch=[32], **policy_kwargs),
        )
        return model.learn(150)

    default, rao = run(), run(gumbel_rao_samples=8)
    assert default.actor.action_dist.gumbel_rao_samples == 1 and rao.actor.action_dist.gumbel_rao_samples == 8
    # The same warm-up, then another gradient: another actor.
    assert np.array_equal(default.replay_buffer.actions[:50], rao.replay_buffer.actions[:50])
    assert not th.equal(default.actor.logits.weight, rao.actor.logits.weight)
    grid = grid_value(th.arange(3.0), th.tensor(3.0)).numpy()
    assert np.isin(rao.replay_buffer.actions[:150], grid).all()
    rao.save(tmp_path / "rao.zip")
    assert IntegerSAC.load(tmp_path / "rao.zip").actor.action_dist.gumbel_rao_samples == 8

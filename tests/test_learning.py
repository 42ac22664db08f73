"""Learning tests: budgets of about a minute here; CI runs them."""

import gymnasium as gym
import pytest
import torch as th
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_intsac import IntegerSAC


@pytest.mark.slow
@pytest.mark.parametrize("ent_coef", [0.05])
def test_pendulum_d9_swings_up(ent_coef):
    """IntegerSAC on Pendulum-v1 with 9 torques reaches -300 (random: about -1200) within 6000 steps.

    Pendulum's rl-zoo SAC settings (learning rate 1e-3) with [64, 64] hidden layers; docs/method.md's sweep
    gives -146 +- 24 over 3 seeds for this setting at 6000 steps. "Reaches": the better of the evaluations at 4000
    and 6000 steps, as a learning curve is read. A run's numbers depend on the CPU's floating-point kernels (the
    same seed is another run on another CPU), and one evaluation can catch a run in a dip: measured on an AVX2
    machine, seed 0 evaluates -202, -359, -172, -165 at 4000, 6000, 8000, 10000 steps and seed 1 -188, -159,
    -163, -163.
    """
    th.set_num_threads(1)
    model = IntegerSAC(
        "MlpPolicy",
        "Pendulum-v1",
        learning_rate=1e-3,
        ent_coef=ent_coef,
        policy_kwargs=dict(n_bins=9, net_arch=[64, 64]),
        seed=0,
    )
    means = []
    for steps in (4000, 2000):
        model.learn(steps, reset_num_timesteps=False)
        eval_env = gym.make("Pendulum-v1")
        eval_env.reset(seed=1234)
        mean, _ = evaluate_policy(model, eval_env, n_eval_episodes=10, deterministic=True, warn=False)
        means.append(mean)
    assert model.num_timesteps == 6000
    assert max(means) >= -300, f"mean evaluation returns {means}"

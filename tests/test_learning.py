"""Learning tests: budgets of about a minute here; CI runs them."""

import gymnasium as gym
import pytest
import torch as th
from stable_baselines3.common.evaluation import evaluate_policy

from sb3_intsac import IntegerSAC


@pytest.mark.slow
@pytest.mark.parametrize("ent_coef", [0.05])
def test_pendulum_d9_swings_up(ent_coef):
    """IntegerSAC on Pendulum-v1 with 9 torques reaches -300 (random: about -1200) in 6000 steps.

    Pendulum's rl-zoo SAC settings (learning rate 1e-3) with [64, 64] hidden layers; docs/method.md's sweep
    gives -146 +- 24 over 3 seeds for this setting at 6000 steps.
    """
    th.set_num_threads(1)
    model = IntegerSAC("MlpPolicy", "Pendulum-v1", learning_rate=1e-3, ent_coef=ent_coef,
                       policy_kwargs=dict(n_bins=9, net_arch=[64, 64]), seed=0)
    model.learn(6000)
    eval_env = gym.make("Pendulum-v1")
    eval_env.reset(seed=1234)
    mean, _ = evaluate_policy(model, eval_env, n_eval_episodes=10, deterministic=True, warn=False)
    assert mean >= -300, f"mean evaluation return {mean:.1f}"

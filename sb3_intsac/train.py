"""
Train an agent, RL Zoo style: ``python -m sb3_intsac.train --algo intsac --env HopperBulletEnv-v0``.

This is rl_zoo3's ``train`` (every flag of ``python -m rl_zoo3.train`` works) with ``intsac`` registered,
the project's ``hyperparams/<algo>.yml`` as default ``-conf`` for ``intsac``, ``sac`` and ``ppo``, and
``--n-bins`` for the grid of a Box action space. See ``docs/training.md``.
"""

from sb3_intsac.zoo import run


def train() -> None:
    """Parse the command line and train (or tune, with ``-optimize``)."""
    run("train")


if __name__ == "__main__":
    train()

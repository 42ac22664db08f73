"""
Evaluate a trained agent, RL Zoo style: ``python -m sb3_intsac.enjoy --algo intsac --env Pendulum-v1 -f logs``.

This is rl_zoo3's ``enjoy`` with ``intsac`` registered; runs are looked up in ``logs`` (the default
``-f`` of ``sb3_intsac.train``). ``--no-render`` evaluates without a window. See ``docs/training.md``.
"""

from sb3_intsac.zoo import run


def enjoy() -> None:
    """Parse the command line, load the run and evaluate it."""
    run("enjoy")


if __name__ == "__main__":
    enjoy()

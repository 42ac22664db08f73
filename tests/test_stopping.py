"""A signal that stops training at the next env step (``sb3_intsac.stopping``), in this process."""

import os
import signal

import pytest
from stable_baselines3.common.callbacks import BaseCallback

from sb3_intsac import Discretize, IntegerSAC
from sb3_intsac.stopping import StopTrainingOnRequest, TrainingStopped, stop_on_signals

pytestmark = pytest.mark.skipif(not hasattr(signal, "SIGTERM") or os.name == "nt", reason="POSIX signals")


class SignalAt(BaseCallback):
    """Send this process ``signum`` at env step ``step``."""

    def __init__(self, step: int, signum: int) -> None:
        super().__init__()
        self.step, self.signum = step, signum

    def _on_step(self) -> bool:
        if self.num_timesteps == self.step:
            os.kill(os.getpid(), self.signum)
        return True


def test_sigterm_stops_learn_at_the_next_step_and_the_handler_comes_back():
    import gymnasium as gym

    model = IntegerSAC(
        "MlpPolicy",
        Discretize(gym.make("Pendulum-v1"), n_bins=5),
        learning_starts=10,
        policy_kwargs=dict(net_arch=[16]),
        seed=0,
    )
    before = signal.getsignal(signal.SIGTERM)
    with stop_on_signals(signal.SIGTERM) as request:
        model.learn(10_000, callback=[SignalAt(50, signal.SIGTERM), StopTrainingOnRequest(request)])
    assert request.signal == "SIGTERM" and bool(request)
    assert model.num_timesteps == 50  # the step the signal came in is the last one
    assert signal.getsignal(signal.SIGTERM) is before


def test_a_second_signal_while_stopping_interrupts_at_once():
    with stop_on_signals(signal.SIGTERM) as request:
        os.kill(os.getpid(), signal.SIGTERM)
        assert request.signal == "SIGTERM"
        with pytest.raises(KeyboardInterrupt, match="SIGTERM again"):
            os.kill(os.getpid(), signal.SIGTERM)


def test_sigterm_ends_a_baselines_evaluation_after_the_step_in_progress(monkeypatch):
    """A baseline that does not learn (the oracle searches for minutes a day) stops between env steps too."""
    from benchmarks import compare
    from benchmarks.runner import train

    calls = []

    class SignalOnTenthAction(train.RandomPolicy):
        def predict(self, observation, state=None, episode_start=None, deterministic=False):
            calls.append(1)
            if len(calls) == 10:
                os.kill(os.getpid(), signal.SIGTERM)
            return super().predict(observation, state, episode_start, deterministic)

    monkeypatch.setattr(train, "RandomPolicy", SignalOnTenthAction)
    (run,) = compare.make_runs(
        compare.parse_args(["--envs", "Pendulum-v1", "--algos", "random", "--seeds", "1", "--eval-episodes", "1000"])
    )
    before = signal.getsignal(signal.SIGTERM)
    with pytest.raises(TrainingStopped, match="stopped by SIGTERM during its evaluation; it is evaluated again"):
        train.run_one(run)
    assert len(calls) == 10  # the step the signal came in is the last one, of 1000 episodes' 200000
    assert signal.getsignal(signal.SIGTERM) is before

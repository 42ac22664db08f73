"""An upper reference for PowerGym: a controller that searches each hour's action with the simulator as its model.

It is a reference, not a controller one could deploy: it sees the hour ahead (each action it tries is solved
for the load of the coming hour, which a real controller would have to forecast) and runs the power flow of
every action it tries. What it answers is how much better than OpenDSS's own controllers (``dss``) an action
per hour can be, so that a learner's score reads against a ceiling as well as against a floor (uniform random).

The search, per hour (coordinate descent on the reward of a short lookahead, control costs included)::

    a = (capacitors and taps where they stand, batteries idle)
    repeat up to max_sweeps times:
        for each block: all regulators shifted together, then each regulator, battery and capacitor alone:
            a = the best of a and every move of that block (each integer the device may take this hour)
        stop when a sweep changed nothing
    score(a) = r(s, a) + the rewards of holding a's capacitors and taps, batteries idle, for lookahead - 1 hours

``r`` is the env's own ``step`` reward, tried from a :meth:`~PowerGymEnv.snapshot` that is restored after every try,
so the search scores what the env pays. The integers a device may take are its whole range, or, with
``max_tap_change`` or ``tap_moves``, a regulator's integers the env's ``action_masks()`` allow. Why the lookahead
and the common shift (``python -m benchmarks.probes.oracle_search --system 13Bus --days 3``,
docs/benchmarks/oracle/search-13bus.md): the day starts with every tap at 32, too high; moving the taps to where the
voltages want them costs about 1.0 of control cost once and saves a few hundredths an hour afterwards, so a one-step
search never pays it (worse than OpenDSS's controllers by 5 a day), and moving one regulator at a time leaves a
capacitor opened early in a local optimum (still behind OpenDSS's); with both, the search is ahead of OpenDSS's
controllers on every day measured, and a lookahead of 24 hours adds little at about 2.5 times the time. It does not
plan the batteries' charge beyond the lookahead, so with ``soc_penalty`` (a cost at the day's end) it is a weaker
reference. A day seen twice (an evaluation draws days with replacement) is searched once.

Cost: a sweep tries ``sum(nvec - 1)`` actions (13Bus 130, 34Bus 258, 123Bus 356, 8500Node 714) and about 32 common
shifts, each stepping up to ``lookahead`` hours; about 2 sweeps an hour (the time of a day per setting: the probe
above; of each benchmark run: the wall-clock column of its table). :meth:`GreedyOracle.estimate_seconds` times the
step and refuses (:class:`SearchTooSlow`) a search that would take longer than it is given.
"""

from __future__ import annotations

import time
from typing import Any

import numpy as np

from ...spaces import mask_blocks
from .env import PowerGymEnv

#: Sweeps assumed per hour by :meth:`GreedyOracle.estimate_seconds` (measured on 13Bus: 1.6 to 1.8, the last one
#: changing nothing)
EXPECTED_SWEEPS = 2


class SearchTooSlow(RuntimeError):
    """The oracle's search would take longer than it was allowed; the message gives the estimate."""


class GreedyOracle:
    """
    A search of each hour's integer action with the env as a perfect model (the module docstring).

    It has SB3's ``predict()``, so ``evaluate_policy`` can score it on the env it searches::

        vec_env = make_vec_env("PowerGym-13Bus-v0", n_envs=1, env_kwargs=dict(load_profiles="test"))
        oracle = GreedyOracle(vec_env.envs[0].unwrapped)
        returns, _ = evaluate_policy(oracle, vec_env, n_eval_episodes=10, return_episode_rewards=True)

    :param env: the PowerGym env to act on (the unwrapped :class:`PowerGymEnv`, between its steps); the search
        steps it and restores it, so what it returns is for the env's next ``step``
    :param lookahead: hours each try is scored over (the action's hour, then holding it); 1 is one-step greedy
    :param max_sweeps: at most this many sweeps over the devices per hour
    :param common_shift: also try shifting all regulators' taps together (False: one device at a time only)
    :raise ValueError: an env that is not a :class:`PowerGymEnv`, ``continuous_battery`` (the search is over
        integers), ``dss_control`` (the env ignores actions), ``max_sweeps < 1``
    """

    def __init__(self, env: PowerGymEnv, lookahead: int = 6, max_sweeps: int = 10, common_shift: bool = True) -> None:
        if not isinstance(env, PowerGymEnv):
            raise ValueError(f"the oracle searches a PowerGymEnv (pass vec_env.envs[0].unwrapped), not {type(env).__name__}")
        if env.continuous_battery:
            raise ValueError("the oracle searches integer actions: continuous_battery=True is not supported")
        if env.dss_control:
            raise ValueError("with dss_control the env ignores its actions: there is nothing for the oracle to choose")
        for name, value in (("lookahead", lookahead), ("max_sweeps", max_sweeps)):
            if not (isinstance(value, int) and not isinstance(value, bool) and value >= 1):
                raise ValueError(f"{name} must be a whole number >= 1, not {value!r}")
        self.lookahead = lookahead
        self.env = env
        self.max_sweeps = max_sweeps
        # regulators first (all together, then each): a capacitor decided while the taps still stand where the day
        # began is a local optimum the descent does not leave
        n_cap, n_reg = env.n_cap, env.n_reg
        regulators = list(range(n_cap, n_cap + n_reg))
        self.blocks = (
            ([regulators] if n_reg > 1 and common_shift else [])
            + [[k] for k in regulators]
            + [[k] for k in range(n_cap + n_reg, len(env.nvec))]
            + [[k] for k in range(n_cap)]
        )
        self._chosen: dict[tuple, np.ndarray] = {}  # the answer for (day, hour, device state) already searched
        self.steps_tried = 0  # power flows run by the search, over its life
        self.sweeps = 0  # sweeps over the devices, over its life

    @property
    def tries_per_sweep(self) -> int:
        """Actions one sweep tries without a tap-rate limit: each device's other integers, ``sum(nvec - 1)``, and
        with several regulators about 32 common shifts of their taps."""
        env = self.env
        shifts = int(env.nvec[env.n_cap]) - 1 if len(self.blocks[0]) > 1 else 0
        return int((env.nvec - 1).sum()) + shifts

    def power_flows_per_day(self) -> int:
        """About how many steps the search runs for one day: 24 hours x :data:`EXPECTED_SWEEPS` x
        :attr:`tries_per_sweep`, each try stepping ``min(lookahead, hours left)`` hours."""
        hours = self.env.horizon
        held = sum(min(self.lookahead, hours - t) for t in range(hours))
        return EXPECTED_SWEEPS * self.tries_per_sweep * held

    def allowed(self) -> list[np.ndarray]:
        """The integers each device may take this hour: its whole range, or with ``max_tap_change`` or ``tap_moves``
        the regulators' integers the env's masks allow (those no step would cut)."""
        nvec = self.env.nvec
        if self.env.max_tap_change is None and self.env.tap_moves is None:
            return [np.arange(n) for n in nvec.tolist()]
        return [np.flatnonzero(block) for block in mask_blocks(self.env._tap_rate_masks(), nvec)]

    def start(self) -> np.ndarray:
        """The search's starting action: capacitors and taps where they stand, batteries idle."""
        return self.env.hold_action()

    def _try(self, snapshot: Any, action: np.ndarray) -> float:
        """The rewards of ``action`` now, then of holding it (batteries idle) for the rest of the lookahead."""
        env = self.env
        env.restore(snapshot)
        total, held = 0.0, action
        for _ in range(min(self.lookahead, env.horizon - env.t)):
            _, reward, _, _, info = env.step(held)
            self.steps_tried += 1
            if not info["converged"]:
                return -np.inf  # a power flow that fails is never chosen
            total += float(reward)
            if held is action:
                held = self.start()  # devices where the action left them, batteries idle
        return total

    @staticmethod
    def _moves(best: np.ndarray, block: list[int], allowed: list[np.ndarray]) -> list[np.ndarray]:
        """The actions one step of the descent tries from ``best``: each other integer of one device, or, for a
        block of several, every common shift that keeps each of them on an integer it may take."""
        if len(block) == 1:
            k = block[0]
            out = []
            for value in allowed[k].tolist():
                if value != best[k]:
                    candidate = best.copy()
                    candidate[k] = value
                    out.append(candidate)
            return out
        low = max(int(allowed[k].min()) - int(best[k]) for k in block)
        high = min(int(allowed[k].max()) - int(best[k]) for k in block)
        out = []
        for shift in range(low, high + 1):
            if shift == 0:
                continue
            candidate = best.copy()
            candidate[block] += shift
            if all(np.isin(candidate[k], allowed[k]) for k in block):
                out.append(candidate)
        return out

    def act(self) -> np.ndarray:
        """
        The action for the env's next hour (the env is left as it was).

        :return: the integers, shape ``(len(nvec),)``, int64
        """
        env = self.env
        key = (env.load_profile, env.t, env.cap_status.tobytes(), env.reg_tap_number.tobytes(), env.bat_kwh.tobytes())
        if key in self._chosen:  # the search is deterministic: a day seen before gets the same answer
            return self._chosen[key].copy()
        snapshot = env.snapshot()
        allowed = self.allowed()
        best = self.start()
        best_reward = self._try(snapshot, best)
        for _ in range(self.max_sweeps):
            self.sweeps += 1
            changed = False
            for block in self.blocks:
                for candidate in self._moves(best, block, allowed):
                    reward = self._try(snapshot, candidate)
                    if reward > best_reward + 1e-12:
                        best, best_reward, changed = candidate, reward, True
            if not changed:
                break
        env.restore(snapshot)
        self._chosen[key] = best.copy()
        return best

    def predict(
        self, observation: Any, state: Any = None, episode_start: Any = None, deterministic: bool = True
    ) -> tuple[np.ndarray, Any]:
        """SB3's ``predict`` for a vectorized env of this one env: the batch of one :meth:`act` (the observation
        is not read: the oracle reads the env's state)."""
        n = len(observation) if not isinstance(observation, dict) else len(next(iter(observation.values())))
        if n != 1:
            raise ValueError(f"the oracle acts on one env, got a batch of {n} observations")
        return self.act()[None], state

    def estimate_seconds(self, episodes: int, limit_s: float | None = None) -> float:
        """
        About how long the search takes for ``episodes`` days, from the time of a few steps measured now (the env
        must be between steps, after ``reset()``; it is left as it was).

        :param episodes: days to be searched
        :param limit_s: if given, raise :class:`SearchTooSlow` when the estimate exceeds it
        :return: the estimate in seconds: ``episodes x power_flows_per_day() x one step``
        """
        env = self.env
        snapshot = env.snapshot()
        action, steps = self.start(), self.steps_tried
        began = time.perf_counter()
        for _ in range(3):
            self._try(snapshot, action)
        step_s = (time.perf_counter() - began) / (self.steps_tried - steps)
        env.restore(snapshot)
        days = min(episodes, len(env.profile_pool))  # a day drawn twice is searched once (the answers are kept)
        estimate = days * self.power_flows_per_day() * step_s
        if limit_s is not None and estimate > limit_s:
            raise SearchTooSlow(
                f"the oracle on {env.system} would take about {estimate / 3600:.2g} h for {days} days "
                f"(about {self.power_flows_per_day()} power flows of {step_s * 1e3:.1f} ms a day, lookahead "
                f"{self.lookahead}), more than the {limit_s / 3600:.2g} h allowed; give it fewer days, a shorter "
                "lookahead or a larger limit"
            )
        return estimate

"""PowerGym's Volt-Var control environments as gymnasium envs (faithful to upstream by default).

Upstream: siemens/powergym ``c9fc6d8`` (Fan, Lee, Wang 2021, MIT licence). The numbers this env
produces are those of upstream's ``Env`` on the same OpenDSS engine: same devices in the same
order, same tap and battery models, same load profiles, same observation vector and reward,
upstream's quirks included (``docs/powergym.md`` lists them). What changed is the interface
(gymnasium 1.x, one OpenDSS context per env, nothing written to disk) and the speed.
"""

from __future__ import annotations

import math
import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from . import data
from .circuit import REG_MAX_TAP, REG_MIN_TAP, REG_NUM_TAPS, REG_TAP_STEP, Circuit, read_battery_csv
from .loads import HOURS, build_profiles, find_load_names, loadshape_files

CAP_W = 1 / 33
REG_W = 1 / 33
REG_ACT_NUM = 33
BAT_ACT_NUM = 33
BAT_MODE_NUM = BAT_ACT_NUM // 2  # action 16 = idle
V_LOW, V_HIGH = 0.95, 1.05

#: Bounds of the observation space. Upstream's bounds (0.8..1.2 pu, 0..33, -1..1) are violated by the
#: env's own observations (B14, B17); these contain every value the env can return (it clips to them).
OBS_V_BOUNDS = (0.0, 10.0)
OBS_DIS_BOUNDS = (-10.0, 10.0)

#: What ``PowerGymEnv(observation=...)`` takes: every node's voltage (upstream's), or the devices' buses' with four
#: statistics of every node's (docs/powergym.md, "The devices' observation").
OBSERVATIONS = ("nodes", "devices")
#: The four statistics of the ``"devices"`` observation, in order.
VOLTAGE_STATISTICS = ("lowest voltage", "highest voltage", "mean under-voltage", "mean over-voltage")


@dataclass(frozen=True)
class EnvSnapshot:
    """What one step changes, so that :meth:`PowerGymEnv.restore` can set an env back (:meth:`PowerGymEnv.snapshot`).

    The devices are written into OpenDSS from these at every step, so the env's own copies and the daily-mode clock
    are the whole state; the power flow's starting point is the last solution, which moves a converged result by
    less than the solver's tolerance.
    """

    t: int
    load_profile: int
    clock: tuple[int, float]
    needs_compile: bool
    arrays: dict[str, np.ndarray]


_STEP_STATE = (
    "cap_status",
    "reg_tap_number",
    "reg_tap",
    "bat_kwh",
    "bat_soc",
    "bat_state",
    "bat_cmd_kw",
    "bat_actual_kw",
)  # the env's attributes a step rewrites


@dataclass(frozen=True)
class SystemInfo:
    """Upstream's ``_SYS_INFO`` and reward weights for one feeder (docs/powergym.md, Reward weights)."""

    name: str
    folder: str
    master: str
    power_w: float
    dis_w: float
    dis_w_soc: float
    soc_w_soc: float
    source_bus: str


SYSTEMS = {
    s.name: s
    for s in (
        SystemInfo("13Bus", "13Bus", "IEEE13Nodeckt_daily.dss", 10.0, 6 / 33, 1 / 33, 20 / 33, "sourcebus"),
        SystemInfo("34Bus", "34Bus", "ieee34Mod1_daily.dss", 1.0, 10 / 33, 4 / 33, 500 / 33, "sourcebus"),
        SystemInfo("123Bus", "123Bus", "IEEE123Master_daily.dss", 10.0, 7 / 33, 5 / 33, 500 / 33, "150"),
        SystemInfo("8500Node", "8500-Node", "Master_daily.dss", 1.0, 200 / 33, 100 / 33, 10000 / 33, "e192860"),
    )
}

#: Files of the 8500Node substitute load shape (docs/powergym.md, 8500Node): 35040 hourly rows, one 24-h profile.
SUBSTITUTE_LOADSHAPE_FILES = (
    "systems/13Bus/loadshape/LoadShape1.CSV",
    "systems/13Bus/loadshape/LoadShape2.CSV",
    "systems/13Bus/loadshape/LoadShape3.CSV",
    "systems/123Bus/loadshape/PaperLoadShape.csv",
)

PHYSICS_MODES = ("upstream", "corrected")


def reward_weights(system: str, soc_penalty: bool = False, scale: float = 1.0) -> dict[str, float]:
    """Upstream's reward weights (``env_register.py``); ``soc_w`` is multiplied by ``scale**2``."""
    info = SYSTEMS[system]
    dis_w, soc_w = (info.dis_w_soc, info.soc_w_soc) if soc_penalty else (info.dis_w, 0.0)
    if scale != 1:
        soc_w = soc_w * scale**2
    return {"power_w": info.power_w, "cap_w": CAP_W, "reg_w": REG_W, "soc_w": soc_w, "dis_w": dis_w}


_UPSTREAM_NAME = re.compile(
    r"^(?P<system>13Bus|34Bus|123Bus|8500Node)(?P<cbat>_cbat)?(?P<soc>_soc)?(?:_s(?P<scale>\d+(?:\.\d+)?|\.\d+))?$"
)


def parse_upstream_name(name: str) -> dict[str, Any]:
    """Constructor kwargs for an upstream env name such as ``"123Bus_soc_s1.5"``.

    The scale is the whole number after ``_s`` (``_s15`` is 15, ``_s2.25`` is 2.25). Upstream's regex
    keeps only one digit after the optional ``x.`` part, so upstream maps ``_s15`` and ``_s10`` to 1.0
    and ``_s2.25`` to 2.2 (B9); pass ``upstream_scale_parsing=True`` to :func:`make_upstream` for that.
    """
    m = _UPSTREAM_NAME.match(name)
    if m is None:
        raise ValueError(
            f"unknown PowerGym env name {name!r}: expected <system>[_cbat][_soc][_s<scale>] with system one of "
            f"{sorted(SYSTEMS)}, e.g. '123Bus_soc_s1.5'"
        )
    kwargs: dict[str, Any] = {"system": m["system"]}
    if m["cbat"]:
        kwargs["continuous_battery"] = True
    if m["soc"]:
        kwargs["soc_penalty"] = True
    if m["scale"] is not None:
        kwargs["scale"] = float(m["scale"])
    return kwargs


def upstream_scale(name: str) -> float | None:
    """The scale upstream's ``env_register.py`` reads from a name (its regex and slicing, bug B9)."""
    m = re.match(r".*(_s)([0-9]*[.])?[0-9]+?", name)
    if m is None or not m.group(0).endswith(tuple("0123456789")):
        return None
    return float(m.group(0)[m.end(1) :])


PROFILE_SPLITS = ("train", "test", "fit", "validation", "all")


def profile_split(num_profiles: int, name: str) -> np.ndarray:
    """
    The load profiles (days) of a named split.

    ``train`` is the even indices and ``test`` the odd ones (upstream's split). ``train`` is cut in two for
    tuning, so that hyperparameters are never chosen on the test days: ``fit`` (indices 0, 4, 8, ...) to train
    on and ``validation`` (indices 2, 6, 10, ...) to score trials on. ``all`` is every index. A system with one
    profile (8500Node's substitute load shape) has only that one in every split.

    :param num_profiles: number of load profiles of the system
    :param name: ``"train"``, ``"test"``, ``"fit"``, ``"validation"`` or ``"all"``
    :return: the indices, int64, ascending
    :raise ValueError: another name
    """
    if name not in PROFILE_SPLITS:
        raise ValueError(
            f"load_profiles must be one of {', '.join(map(repr, PROFILE_SPLITS))} or a list of indices, not {name!r}"
        )
    every = np.arange(num_profiles, dtype=np.int64)
    if name == "all" or num_profiles == 1:
        return every
    start, step = {"train": (0, 2), "test": (1, 2), "fit": (0, 4), "validation": (2, 4)}[name]
    return every[start::step]


class PowerGymEnv(gym.Env):
    """Volt-Var control of an IEEE distribution feeder with integer device actions (PowerGym).

    One step is one hour; an episode is one day (24 steps, then ``truncated=True``).

    Action (discrete battery): ``MultiDiscrete([2]*nC + [33]*nR + [33]*nB)``, in this order: capacitor
    open/closed, regulator tap number 0..32 (ratio 0.9..1.1), battery level 0..32 (16 idle, above 16
    discharge, below charge). With ``continuous_battery`` it is ``Tuple(MultiDiscrete([2]*nC +
    [33]*nR), Box(-1, 1, (nB,)))`` (a flat vector of both parts is accepted too).

    Observation (float32): per-unit voltages of every node (buses in OpenDSS order, nodes sorted),
    capacitor states, tap *ratios*, then ``[soc, discharge power / max_kw]`` per battery.

    Reward: ``-power_w * loss_ratio + voltage_violation + control_cost``; ``info`` carries the terms
    and upstream's averages (see ``docs/powergym.md``).

    :param system: ``"13Bus"``, ``"34Bus"``, ``"123Bus"`` or ``"8500Node"``
    :param soc_penalty: upstream's ``_soc`` variant (terminal state-of-charge penalty, other weights)
    :param continuous_battery: upstream's ``_cbat`` variant (a ``Box`` battery action)
    :param scale: upstream's ``_s<scale>`` variant: every load multiplier times ``scale``, ``soc_w`` times ``scale**2``
    :param data_dir: folder holding upstream's ``systems/`` (default: ``$SB3_INTSAC_POWERGYM_DATA``, else the user cache)
    :param load_profiles: the profiles ``reset()`` draws from when none is given: a split of
        :func:`profile_split` (``"train"``, ``"test"``, ``"fit"``, ``"validation"``, ``"all"``) or a sequence of
        indices
    :param substitute_load_shape: 8500Node only: use the one-profile substitute (docs/powergym.md, 8500Node) when
        ``bic_loadshape.csv`` is absent
    :param dss_control: baseline: OpenDSS's own RegControls/CapControls act, the action is ignored and
        batteries stay idle (upstream's ``dss_act``); same reward accounting
    :param physics: ``"upstream"`` (default, upstream's numbers) or ``"corrected"``: battery kvar from the
        power factor, 3-phase delta batteries rated line-to-line, kWh not rounded
    :param reset_mode: ``"soft"`` (default: rewrite loadshapes and devices, re-initialize the solution;
        bit-identical to a recompile) or ``"compile"`` (recompile the circuit at every reset, as upstream)
    :param download: allow downloading the data into the user cache when it is missing
    :param render_mode: ``None`` or ``"rgb_array"``
    :param max_tap_change: utility practice: each regulator moves at most this many taps per hour from its current
        tap (a larger move is cut to the limit; the tap starts each day at 32, as upstream's); the env then has
        ``action_masks()`` (sb3-contrib's convention, one entry per integer of each dimension) giving the taps
        within reach, which the integer algorithms train with (docs/masks.md). Default None: no limit, no masks
    :param tap_masks: with ``max_tap_change`` or ``tap_moves``, whether the env offers ``action_masks()`` (default
        True); False keeps the limit (larger moves are cut, moves past the tap range's ends stop at them) but does
        not tell the agent: the ablation of the masks
    :param tap_moves: relative tap actions, as utilities command regulators (raise / lower): each regulator's action
        is a move of ``-k..+k`` taps from its current tap (integer ``j`` moves ``j - k``), so the rate limit is the
        action space itself; the masks then forbid only the moves past the ends of the tap range (0..32).
        Capacitors and batteries as without it. Default None: absolute tap numbers. Not with ``max_tap_change``
    :param observation: ``"nodes"`` (default, upstream's): every node's per-unit voltage, then the devices' states;
        ``"devices"``: the voltages of the nodes of the buses the devices connect to (each capacitor's bus, the bus a
        regulator regulates, each battery's; each bus once, in ``bus_names`` order), four statistics of every node's
        voltage (:data:`VOLTAGE_STATISTICS`: the lowest and highest node voltage, and the under- and over-voltage
        beyond 0.95 / 1.05 pu summed over the buses and divided by their number: the reward's voltage term in two
        parts, per bus), then the devices' states as with ``"nodes"``. For the large feeders: 8500Node's 8573
        numbers become 84 (docs/powergym.md, "The devices' observation"). The reward is the same
    """

    metadata: ClassVar[dict[str, Any]] = {"render_modes": ["rgb_array"], "render_fps": 4}  # type: ignore[misc]

    def __init__(
        self,
        system: str = "13Bus",
        *,
        soc_penalty: bool = False,
        continuous_battery: bool = False,
        scale: float = 1.0,
        data_dir: None | str | Path = None,
        load_profiles: str | Sequence[int] = "train",
        substitute_load_shape: bool = False,
        dss_control: bool = False,
        physics: str = "upstream",
        reset_mode: str = "soft",
        download: bool = True,
        render_mode: str | None = None,
        max_tap_change: int | None = None,
        tap_masks: bool = True,
        tap_moves: int | None = None,
        observation: str = "nodes",
    ):
        super().__init__()
        if observation not in OBSERVATIONS:
            raise ValueError(f"observation must be one of {OBSERVATIONS}, not {observation!r}")
        self.observation = observation
        for name, value, top in (("max_tap_change", max_tap_change, None), ("tap_moves", tap_moves, REG_NUM_TAPS)):
            if value is not None and not (
                isinstance(value, (int, np.integer)) and not isinstance(value, bool) and 1 <= value <= (top or value)
            ):
                bound = f"between 1 and {top}" if top else ">= 1"
                raise ValueError(f"{name} must be a whole number {bound} (or None), not {value!r}")
        if max_tap_change is not None and tap_moves is not None:
            raise ValueError(
                "max_tap_change and tap_moves are two forms of the rate limit: give one (tap_moves=k "
                "limits each move to k taps by its action space)"
            )
        if not isinstance(tap_masks, (bool, np.bool_)):
            raise ValueError(f"tap_masks must be True or False, not {tap_masks!r}")
        if not tap_masks and max_tap_change is None and tap_moves is None:
            raise ValueError("tap_masks=False is a setting of the tap-rate limit: give max_tap_change or tap_moves too")
        self.max_tap_change = None if max_tap_change is None else int(max_tap_change)
        self.tap_moves = None if tap_moves is None else int(tap_moves)
        if (self.max_tap_change is not None or self.tap_moves is not None) and tap_masks:
            self.action_masks = self._tap_rate_masks  # only then does the env have masks (found by get_wrapper_attr)
        if system not in SYSTEMS:
            raise ValueError(f"unknown PowerGym system {system!r}; choose one of {list(SYSTEMS)}")
        if physics not in PHYSICS_MODES:
            raise ValueError(f"physics must be one of {PHYSICS_MODES}, not {physics!r}")
        if reset_mode not in ("soft", "compile"):
            raise ValueError(f"reset_mode must be 'soft' or 'compile', not {reset_mode!r}")
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or 'rgb_array', not {render_mode!r}")
        if not (isinstance(scale, (int, float)) and math.isfinite(scale) and scale > 0):
            raise ValueError(f"scale must be a positive number, not {scale!r}")
        self.system_info = SYSTEMS[system]
        self.system = system
        self.soc_penalty = bool(soc_penalty)
        self.continuous_battery = bool(continuous_battery)
        self.scale = float(scale)
        self.dss_control = bool(dss_control)
        self.physics = physics
        self.reset_mode = "compile" if dss_control else reset_mode
        self.render_mode = render_mode
        self._feeder_layout: Any = None  # render()'s picture of the circuit, made on first use
        self.weights = reward_weights(system, soc_penalty, scale)
        self.power_w = self.weights["power_w"]
        self.cap_w, self.reg_w = self.weights["cap_w"], self.weights["reg_w"]
        self.soc_w, self.dis_w = self.weights["soc_w"], self.weights["dis_w"]
        self.horizon = HOURS

        # ---- data
        self._download = download
        self.data_dir = data.find_data_dir(data_dir, self.system_info.folder, download=download)
        self.system_dir = self.data_dir / "systems" / self.system_info.folder
        master = self.system_dir / self.system_info.master
        self.load_names = find_load_names(master)
        self.loadshape_files = self._loadshape_files(substitute_load_shape)
        self.profiles = build_profiles(self.loadshape_files, len(self.load_names), self.scale)
        self.num_profiles = len(self.profiles)
        self.profile_pool = self._profile_pool(load_profiles)

        # ---- circuit
        self.circuit = Circuit(master, self.load_names, read_battery_csv(self.system_dir / "Battery.csv"), dss_control)
        c = self.circuit
        self.cap_names = [f"Capacitor.{n}" for n in c.cap_names]
        self.reg_names = [f"Regulator.{n}" for n in c.reg_names]
        self.bat_names = [f"Battery.{n}" for n in c.bat_names]
        self.bus_names = c.bus_names
        self.bus_nnodes = c.bus_nnodes
        self.n_cap, self.n_reg, self.n_bat = len(c.cap_names), len(c.reg_names), len(c.bat_names)
        self._corrected = physics == "corrected"
        if self._corrected:
            self._rate_delta_batteries()

        self._set_up_batteries()
        self._set_up_spaces()

        self._bus_first_node = c.bus_first_node
        self._needs_compile = False  # the constructor just compiled
        self.t = 0
        self.load_profile: int | None = None
        self._reset_state()

    # ------------------------------------------------------------------ construction helpers
    def _set_up_batteries(self) -> None:
        """The batteries' ratings, initial charge and the power of each of their 33 levels (docs/powergym.md)."""
        c = self.circuit
        bats = c.batteries
        self.bat_max_kw = np.array([b.max_kw for b in bats])
        self.bat_pf = np.array([b.pf for b in bats])
        self.bat_max_kwh = np.array([b.max_kwh for b in bats])
        self.bat_initial_kwh = np.array([b.initial_kwh for b in bats])
        self.bat_initial_soc = self.bat_initial_kwh / self.bat_max_kwh
        self.bat_delta_kw = self.bat_max_kw / BAT_MODE_NUM
        # avail_kw[i, b] = (i - 16) * max_kw / 16  (> 0 discharge)
        self.bat_avail_kw = (np.arange(BAT_ACT_NUM)[:, None] - BAT_MODE_NUM) * self.bat_delta_kw[None, :]
        self.bat_duration = c.dss.ActiveCircuit.Solution.StepSize / 3600.0
        # plain-Python copies for the per-step arithmetic on a handful of devices
        self._bat_max_kw_list = self.bat_max_kw.tolist()
        self._bat_max_kwh_list = self.bat_max_kwh.tolist()
        self._bat_delta_list = self.bat_delta_kw.tolist()
        self._bat_avail_list = self.bat_avail_kw.T.tolist()
        self._bat_pf_list = self.bat_pf.tolist()
        self._bat_tan_phi = [math.tan(math.acos(pf)) for pf in self._bat_pf_list]

    def _set_up_spaces(self) -> None:
        """The action space (one integer per device, or the continuous-battery Tuple) and the observation space."""
        c = self.circuit
        reg_integers = REG_ACT_NUM if self.tap_moves is None else 2 * self.tap_moves + 1
        self.nvec = np.array([2] * self.n_cap + [reg_integers] * self.n_reg + [BAT_ACT_NUM] * self.n_bat, dtype=np.int64)
        if self.continuous_battery:
            self.action_space = spaces.Tuple(
                (
                    spaces.MultiDiscrete(self.nvec[: self.n_cap + self.n_reg]),
                    spaces.Box(-1.0, 1.0, (self.n_bat,), dtype=np.float32),
                )
            )
        else:
            self.action_space = spaces.MultiDiscrete(self.nvec)
        self._obs_nodes: np.ndarray | None = None  # the nodes whose voltages the observation holds (None: all)
        n_stats = 0
        if self.observation == "devices":
            buses = sorted({b for kind in c.device_buses().values() for b in kind if b is not None})
            self._obs_nodes = np.concatenate([np.arange(c.bus_nnodes[b]) + c.bus_first_node[b] for b in buses]).astype(np.intp)
            n_stats = len(VOLTAGE_STATISTICS)
        n = c.num_nodes if self._obs_nodes is None else len(self._obs_nodes)
        # the statistics: two voltages, then two mean violations, each at most the largest voltage's
        stats_low = [OBS_V_BOUNDS[0]] * 2 + [0.0] * 2
        stats_high = [OBS_V_BOUNDS[1]] * 4
        low = np.concatenate(
            [
                np.full(n, OBS_V_BOUNDS[0]),
                stats_low[:n_stats],
                np.zeros(self.n_cap),
                np.full(self.n_reg, REG_MIN_TAP),
                np.tile([0.0, OBS_DIS_BOUNDS[0]], self.n_bat),
            ]
        ).astype(np.float32)
        high = np.concatenate(
            [
                np.full(n, OBS_V_BOUNDS[1]),
                stats_high[:n_stats],
                np.ones(self.n_cap),
                np.full(self.n_reg, REG_MAX_TAP),
                np.tile([1.0, OBS_DIS_BOUNDS[1]], self.n_bat),
            ]
        ).astype(np.float32)
        n += n_stats
        # the tap ratio is computed in float64 and may round above 1.1 in float32; widen by one ulp
        high[n + self.n_cap : n + self.n_cap + self.n_reg] = np.nextafter(np.float32(REG_MAX_TAP), np.float32(2))
        low[n + self.n_cap : n + self.n_cap + self.n_reg] = np.nextafter(np.float32(REG_MIN_TAP), np.float32(0))
        self._obs_low, self._obs_high = low, high
        self.observation_space = spaces.Box(low, high, dtype=np.float32)
        self.obs_dim = len(low)

    def _loadshape_files(self, substitute: bool) -> list[Path]:
        folder = self.system_dir / "loadshape"
        files = loadshape_files(folder, data.folder_files(f"systems/{self.system_info.folder}/loadshape"))
        if files:
            return files
        if self.system != "8500Node":
            raise data.PowerGymDataError(f"no loadshape CSVs in {self.system_dir / 'loadshape'}. {data.HOW_TO_GET}")
        if not substitute:
            raise data.PowerGymDataError(
                f"8500Node's daily load shape {self.system_dir / 'loadshape' / 'bic_loadshape.csv'} is missing "
                "(it is not in every copy of upstream's data). Put it there, or pass substitute_load_shape=True to use "
                "the substitute profile built from the 13Bus and 123Bus load shapes (one profile; see docs/powergym.md)."
            )
        try:
            data.verify(self.data_dir, SUBSTITUTE_LOADSHAPE_FILES)
        except data.PowerGymDataError:
            if not (self._download and self.data_dir == data.default_cache_dir()):
                raise
            data.fetch(self.data_dir, SUBSTITUTE_LOADSHAPE_FILES)
        return [self.data_dir / p for p in SUBSTITUTE_LOADSHAPE_FILES]

    def _profile_pool(self, load_profiles) -> np.ndarray:
        if isinstance(load_profiles, str):
            return profile_split(self.num_profiles, load_profiles)
        pool = np.array([self._check_profile(i) for i in load_profiles], dtype=np.int64)
        if len(pool) == 0:
            raise ValueError("load_profiles is empty")
        return pool

    def _check_profile(self, idx) -> int:
        if isinstance(idx, (bool, np.bool_)) or not isinstance(idx, (int, np.integer)):
            raise ValueError(f"load_profile must be an integer, not {idx!r}")  # noqa: TRY004 (bad input is a ValueError)
        if not 0 <= idx < self.num_profiles:
            raise ValueError(
                f"load_profile {idx} does not exist: {self.system} has {self.num_profiles} profiles "
                f"(0..{self.num_profiles - 1})"
            )
        return int(idx)

    def _rate_delta_batteries(self) -> None:
        """Corrected physics: a 3-phase delta generator's kV is line-to-line (fixes B6)."""
        c = self.circuit.dss.ActiveCircuit
        self._kv_fixes = []
        for name in self.circuit.bat_names:
            c.Generators.Name = name
            if c.Generators.Phases == 3 and c.Generators.IsDelta:
                c.SetActiveElement(f"Generator.{name}")
                c.SetActiveBus(c.ActiveCktElement.BusNames[0])
                kv_ll = c.ActiveBus.kVBase * math.sqrt(3)
                if abs(c.Generators.kV - kv_ll) / kv_ll > 0.2:
                    self._kv_fixes.append((name, kv_ll))
        self._apply_kv_fixes()

    def _apply_kv_fixes(self) -> None:
        for name, kv in getattr(self, "_kv_fixes", []):
            self.circuit.set_generator_kv(name, kv)

    # ------------------------------------------------------------------ gymnasium API
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        if self.circuit is None:
            raise RuntimeError("the env is closed")
        options = dict(options or {})
        profile = options.pop("load_profile", None)
        if options:
            raise ValueError(f"unknown reset options {sorted(options)}; the only option is 'load_profile'")
        if profile is None:
            profile = int(self.profile_pool[self.np_random.integers(len(self.profile_pool))])
        self.load_profile = self._check_profile(profile)

        c = self.circuit
        if self.reset_mode == "compile" or self._needs_compile:
            c.compile()
            if self._corrected:
                self._apply_kv_fixes()
            c.set_load_profile(self.profiles[self.load_profile])
            c.reset_regulators()
        else:
            c.set_load_profile(self.profiles[self.load_profile])
            c.reset_devices()
            c.command("Set mode=Daily number=1 hour=0 stepsize=3600 sec=0")  # re-initializes the solution
        self._needs_compile = False
        self._reset_state()
        converged = c.solve_no_control()
        self._needs_compile = not converged
        obs = self._observation(c.node_voltages_pu())
        info = {"load_profile": self.load_profile, "converged": converged}
        return obs, info

    def _reset_state(self) -> None:
        self.t = 0
        self.cap_status = np.ones(self.n_cap, dtype=np.int64)
        self.reg_tap_number = np.full(self.n_reg, REG_NUM_TAPS, dtype=np.int64)
        self.reg_tap = np.full(self.n_reg, REG_MAX_TAP)
        self.bat_kwh = self.bat_initial_kwh.copy()
        self.bat_soc = self.bat_kwh / self.bat_max_kwh
        self.bat_state = np.full(self.n_bat, BAT_MODE_NUM, dtype=np.int64)
        self.bat_cmd_kw = np.zeros(self.n_bat)
        self.bat_actual_kw = np.zeros(self.n_bat)

    def step(self, action):
        if self.load_profile is None or self.circuit is None:
            raise RuntimeError("call reset() before step()" if self.circuit is not None else "the env is closed")
        if self.dss_control:
            cap_diff, reg_diff, dis_err, converged = self._step_opendss_controls()
        else:
            cap_diff, reg_diff, dis_err, converged = self._step_agent_action(action)
        soc_err, converged = self._update_batteries(converged)
        self.t += 1

        c = self.circuit
        voltages = c.node_voltages_pu()
        loss_ratio = -c.losses_kw() / c.total_power_kw()
        if not (math.isfinite(loss_ratio) and np.isfinite(voltages).all()):
            converged = False
            voltages = np.nan_to_num(voltages, nan=0.0, posinf=0.0, neginf=0.0)
            if not math.isfinite(loss_ratio):
                loss_ratio = 1.0
        if not converged:
            self._needs_compile = True  # start the next episode from a fresh compile
        loss_ratio = min(max(loss_ratio, 0.0), 1.0)
        vol_reward = self._voltage_reward(voltages)
        soc_term = self.soc_w * soc_err if self.t == self.horizon else 0.0
        ctrl_reward = -(self.cap_w * cap_diff + self.reg_w * reg_diff + soc_term + self.dis_w * dis_err)
        reward = -self.power_w * loss_ratio + vol_reward + ctrl_reward
        n_bat = self.n_bat
        info = {
            "power_loss_ratio": loss_ratio,
            "vol_reward": vol_reward,
            "ctrl_reward": ctrl_reward,
            "av_cap_err": cap_diff / (self.n_cap + 1e-10),
            "av_reg_err": reg_diff / (self.n_reg + 1e-10),
            "av_dis_err": dis_err / (n_bat + 1e-10),
            "av_soc_err": soc_err / (n_bat + 1e-10),
            "av_soc": float(self.bat_soc.sum()) / (n_bat + 1e-10),
            "converged": converged,
        }
        obs = self._observation(voltages)
        return obs, float(reward), False, self.t >= self.horizon, info

    def _step_agent_action(self, action) -> tuple[float, float, float, bool]:
        """
        Apply the agent's action to the devices and solve the circuit.

        :return: capacitor switchings, tap moves, the batteries' discharge error, whether the solution converged
        """
        c = self.circuit
        caps, taps, bat = self._parse_action(action)
        taps = self.tap_numbers(taps)
        cap_list, tap_list = caps.tolist(), taps.tolist()
        cap_diff = sum(abs(p - a) for p, a in zip(self.cap_status.tolist(), cap_list))
        ratios = [n * ((REG_MAX_TAP - REG_MIN_TAP) / REG_NUM_TAPS) + REG_MIN_TAP for n in tap_list]
        reg_diff = sum(abs((p - r) / REG_TAP_STEP) for p, r in zip(self.reg_tap.tolist(), ratios))
        self.cap_status, self.reg_tap_number, self.reg_tap = caps, taps, np.array(ratios)
        c.set_capacitors(cap_list)
        c.set_regulators(tap_list, ratios)
        kw, dis_err = self._battery_command(bat)
        if self._corrected:
            kvar = [p * q for p, q in zip(kw, self._bat_tan_phi)]
        else:
            kvar = [p / pf for p, pf in zip(kw, self._bat_pf_list)]  # B5
        c.set_generators(kw, kvar)
        self.bat_cmd_kw = np.array(kw)
        return cap_diff, reg_diff, sum(dis_err), c.solve()

    def _step_opendss_controls(self) -> tuple[float, float, float, bool]:
        """
        The baseline (upstream's ``dss_step``): OpenDSS's controllers act during the solution, the batteries stay
        idle; the switchings and tap moves are read back from OpenDSS.

        :return: as :meth:`_step_agent_action`
        """
        c = self.circuit
        prev_caps, prev_taps = c.capacitor_states(), self._tap_numbers(c.regulator_taps())
        self.bat_state = np.full(self.n_bat, BAT_MODE_NUM, dtype=np.int64)
        self.bat_cmd_kw = np.zeros(self.n_bat)
        converged = c.solve()
        self.cap_status = c.capacitor_states()
        self.reg_tap = c.regulator_taps()
        self.reg_tap_number = self._tap_numbers(self.reg_tap)
        cap_diff = float(np.abs(prev_caps - self.cap_status).sum())
        reg_diff = float(np.abs(prev_taps - self.reg_tap_number).sum())
        return cap_diff, reg_diff, 0.0, converged

    def _update_batteries(self, converged: bool) -> tuple[float, bool]:
        """
        The stored energy after the hour, from the power the batteries actually delivered.

        :return: the state-of-charge error (distance from the initial charge) and ``converged`` (False when the
            batteries' power is not finite)
        """
        actual = self.circuit.generator_powers_kw()
        if self.n_bat and not np.isfinite(actual).all():
            actual, converged = np.nan_to_num(actual), False
        self.bat_actual_kw = actual
        kwh = np.minimum(np.maximum(self.bat_kwh + actual * self.bat_duration, 0.0), self.bat_max_kwh)
        self.bat_kwh = kwh if self._corrected else np.rint(kwh)  # B7: Python round(), ties to even
        self.bat_soc = self.bat_kwh / self.bat_max_kwh
        soc_err = float(np.abs(self.bat_soc - self.bat_initial_soc).sum()) if self.n_bat else 0.0
        return soc_err, converged

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self.circuit is None:
            raise RuntimeError("the env is closed: render() needs an open env")
        from .render import feeder_layout, render_feeder

        if self._feeder_layout is None:  # depends on the circuit only
            self._feeder_layout = feeder_layout(self.circuit)
        return render_feeder(self.device_state(), self._feeder_layout, self.system)

    def snapshot(self) -> EnvSnapshot:
        """
        The env's state between two steps, to try a step and take it back (:meth:`restore`): a model-based
        controller's lookahead (:mod:`sb3_intsac.envs.powergym.oracle`).

        :raise RuntimeError: before ``reset()``, after ``close()``, or with ``dss_control`` (OpenDSS's controllers
            keep state of their own)
        """
        if self.load_profile is None or self.circuit is None:
            raise RuntimeError("call reset() first" if self.circuit is not None else "the env is closed")
        if self.dss_control:
            raise RuntimeError(
                "snapshot() needs the agent's actions: with dss_control OpenDSS's controllers keep state of their own"
            )
        arrays = {name: np.array(getattr(self, name), copy=True) for name in _STEP_STATE}
        return EnvSnapshot(self.t, self.load_profile, self.circuit.clock(), self._needs_compile, arrays)

    def restore(self, snapshot: EnvSnapshot) -> None:
        """
        Set the env back to a :meth:`snapshot` taken in the same episode (the next ``step`` then gives what it would
        have given then).

        :raise ValueError: a snapshot of another day (``reset()`` since, with another load profile)
        """
        if self.circuit is None:
            raise RuntimeError("the env is closed")
        if snapshot.load_profile != self.load_profile:
            raise ValueError(
                f"the snapshot is of load profile {snapshot.load_profile}, the env is on "
                f"{self.load_profile}: restore() works within one episode"
            )
        self.t = snapshot.t
        self._needs_compile = snapshot.needs_compile
        for name, value in snapshot.arrays.items():
            setattr(self, name, value.copy())
        self.circuit.set_clock(*snapshot.clock)

    def tap_numbers(self, regulator_action: np.ndarray) -> np.ndarray:
        """
        The tap numbers (0..32) a step moves the regulators to, from the regulators' part of an action: the
        integers themselves, cut to ``max_tap_change`` from the current taps when it is set, or with ``tap_moves``
        the current taps moved by ``integer - tap_moves``, stopping at the ends of the range.

        :param regulator_action: one integer per regulator
        :return: int64, one tap number per regulator
        """
        taps = np.asarray(regulator_action, dtype=np.int64)
        if self.tap_moves is not None:
            return np.clip(self.reg_tap_number + taps - self.tap_moves, 0, REG_NUM_TAPS)
        if self.max_tap_change is not None:  # a regulator cannot move further than the limit in one hour
            return np.clip(taps, self.reg_tap_number - self.max_tap_change, self.reg_tap_number + self.max_tap_change)
        return taps

    def hold_action(self) -> np.ndarray:
        """
        The integer action that leaves the capacitors and taps where they are and the batteries idle (the integers
        of :attr:`nvec`; with ``continuous_battery``, the integer part only).
        """
        taps = np.full(self.n_reg, self.tap_moves) if self.tap_moves is not None else self.reg_tap_number
        idle = np.full(0 if self.continuous_battery else self.n_bat, BAT_MODE_NUM)
        return np.concatenate([self.cap_status, taps, idle]).astype(np.int64)

    def _tap_rate_masks(self) -> np.ndarray:
        """
        The integers a step would not cut (``action_masks()`` with ``max_tap_change`` or ``tap_moves``): every
        capacitor and battery integer, and for each regulator the taps at most ``max_tap_change`` from its current
        one, or the moves that keep it within 0..32.

        :return: flat boolean mask, one entry per integer of each integer dimension (``sum`` of the ``nvec`` of the
            integer part of the action space)
        """
        n_int = self.n_cap + self.n_reg + (0 if self.continuous_battery else self.n_bat)
        mask = np.ones(int(self.nvec[:n_int].sum()), dtype=bool)
        width = int(self.nvec[self.n_cap]) if self.n_reg else 0
        integers = np.arange(width)
        for r, current in enumerate(self.reg_tap_number.tolist()):
            start = 2 * self.n_cap + r * width
            if self.tap_moves is not None:
                allowed = (current + integers - self.tap_moves >= 0) & (current + integers - self.tap_moves <= REG_NUM_TAPS)
            else:
                assert self.max_tap_change is not None
                allowed = np.abs(integers - current) <= self.max_tap_change
            mask[start : start + width] = allowed
        return mask

    def device_state(self) -> dict[str, Any]:
        """
        What the devices and the feeder are doing now, for plots and logs (copies, safe to keep).

        :return: ``hour`` (steps taken this episode), ``load_profile``, ``capacitors`` (0 open, 1 closed, one per
            capacitor), ``taps`` (tap numbers 0..32, one per regulator), ``battery_kw`` (commanded power,
            positive = discharge, one per battery), ``battery_soc`` and ``voltages`` (per-unit, every node);
            plus the device names ``capacitor_names``, ``regulator_names`` and ``battery_names``
        :raise RuntimeError: before ``reset()`` or after ``close()``
        """
        if self.load_profile is None or self.circuit is None:
            raise RuntimeError("call reset() first" if self.circuit is not None else "the env is closed")
        return dict(
            hour=int(self.t),
            load_profile=int(self.load_profile),
            capacitors=np.array(self.cap_status, dtype=np.int64),
            taps=np.array(self.reg_tap_number, dtype=np.int64),
            battery_kw=np.array(self.bat_cmd_kw, dtype=np.float64),
            battery_soc=np.array(self.bat_soc, dtype=np.float64),
            voltages=np.array(self.circuit.node_voltages_pu(), dtype=np.float64),
            capacitor_names=list(self.cap_names),
            regulator_names=list(self.reg_names),
            battery_names=list(self.bat_names),
        )

    def close(self):
        """Free the OpenDSS circuit (the env cannot be used afterwards)."""
        if self.circuit is not None:
            self.circuit.close()
            self.circuit = None

    # ------------------------------------------------------------------ pieces of a step
    def _parse_action(self, action):
        """Check an action and split it into capacitor, tap and battery parts (raise ValueError naming the device)."""
        n_cr = self.n_cap + self.n_reg
        if self.continuous_battery:
            if isinstance(action, tuple) and len(action) == 2:
                discrete, bat = action
            else:
                flat = np.asarray(action)
                if flat.ndim != 1 or flat.shape[0] != n_cr + self.n_bat:
                    raise ValueError(
                        f"{self.system} continuous-battery action must be a tuple (MultiDiscrete of {n_cr}, Box of "
                        f"{self.n_bat}) or a flat vector of {n_cr + self.n_bat}; got shape {flat.shape}"
                    )
                discrete, bat = flat[:n_cr], flat[n_cr:]
            ints = self._integers(discrete, n_cr, self.nvec[:n_cr])
            bat = np.asarray(bat, dtype=np.float64)
            if bat.shape != (self.n_bat,):
                raise ValueError(f"{self.system} battery action must have shape ({self.n_bat},), got {bat.shape}")
            for k, x in enumerate(bat):
                if not (-1.0 <= x <= 1.0):
                    raise ValueError(f"action for {self.bat_names[k]} must be in [-1, 1], got {x}")
        else:
            ints = self._integers(action, len(self.nvec), self.nvec)
            bat = ints[n_cr:]
        return ints[: self.n_cap], ints[self.n_cap : n_cr], bat

    def _device_name(self, k: int) -> str:
        names = self.cap_names + self.reg_names + self.bat_names
        return names[k]

    def _integers(self, action, size: int, nvec: np.ndarray) -> np.ndarray:
        a = np.asarray(action)
        if a.shape != (size,):
            raise ValueError(
                f"{self.system} action must have shape ({size},) (one entry per device: "
                f"{self._device_list(size)}), got shape {a.shape}"
            )
        if a.dtype.kind not in "iufb":
            raise ValueError(f"{self.system} action must be integers, got dtype {a.dtype}")
        if a.dtype.kind == "f":
            bad = ~np.isfinite(a) | (a != np.round(a))
            if bad.any():
                k = int(np.flatnonzero(bad)[0])
                raise ValueError(f"action for {self._device_name(k)} must be an integer, got {a[k]}")
        bad = (a < 0) | (a >= nvec)  # on the values as given (1e20 does not fit in an int64)
        if bad.any():
            k = int(np.flatnonzero(bad)[0])
            raise ValueError(f"action for {self._device_name(k)} must be in 0..{nvec[k] - 1}, got {a[k]}")
        return a.astype(np.int64)

    def _device_list(self, size: int) -> str:
        names = (self.cap_names + self.reg_names + self.bat_names)[:size]
        return ", ".join(names) if len(names) <= 8 else f"{', '.join(names[:4])}, ..., {names[-1]}"

    def _battery_command(self, bat):
        """
        Commanded kW per battery (> 0 discharge) and discharge errors, with upstream's energy limits
        (docs/powergym.md, Spaces).
        """
        kw, dis_err = [], []
        duration = self.bat_duration
        if self.continuous_battery:
            for x, kwh, max_kw, max_kwh in zip(
                bat.tolist(), self.bat_kwh.tolist(), self._bat_max_kw_list, self._bat_max_kwh_list
            ):
                p = min(max(x, -1.0), 1.0) * max_kw
                p = min(kwh / duration, p) if p > 0 else max((kwh - max_kwh) / duration, p)
                kw.append(p)
                dis_err.append(max(0.0, p) / max_kw)
            self.bat_state = np.full(self.n_bat, -1, dtype=np.int64)
            return kw, dis_err
        states = []
        for i, kwh, max_kw, max_kwh, delta, avail in zip(
            bat.tolist(),
            self.bat_kwh.tolist(),
            self._bat_max_kw_list,
            self._bat_max_kwh_list,
            self._bat_delta_list,
            self._bat_avail_list,
        ):
            i = min(max(i, 0), BAT_ACT_NUM - 1)
            if i > BAT_MODE_NUM and avail[i] > kwh / duration:
                i -= math.ceil((avail[i] - kwh / duration) / delta - 1e-8)
            elif i < BAT_MODE_NUM and avail[i] < (kwh - max_kwh) / duration:
                i += math.ceil(((kwh - max_kwh) / duration - avail[i]) / delta - 1e-8)
            states.append(i)
            kw.append(avail[i])
            dis_err.append(max(0.0, avail[i]) / max_kw)
        self.bat_state = np.array(states, dtype=np.int64)
        return kw, dis_err

    @staticmethod
    def _tap_numbers(ratios: np.ndarray) -> np.ndarray:
        return np.rint((ratios - REG_MIN_TAP) / REG_TAP_STEP).astype(np.int64)

    def _observation(self, voltages: np.ndarray) -> np.ndarray:
        bat = np.empty(2 * self.n_bat)
        bat[0::2] = self.bat_soc
        bat[1::2] = -self.bat_actual_kw / self.bat_max_kw
        if self._obs_nodes is None:
            block = voltages
        else:
            under, over = self._violations(voltages)
            stats = [voltages.min(), voltages.max(), under.mean(), over.mean()]
            block = np.concatenate([voltages[self._obs_nodes], stats])
        obs = np.concatenate([block, self.cap_status, self.reg_tap, bat]).astype(np.float32)
        np.maximum(obs, self._obs_low, out=obs)
        return np.minimum(obs, self._obs_high, out=obs)

    def _violations(self, voltages: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Per bus, how far its lowest node is below 0.95 pu and its highest above 1.05 pu (0 within the band)."""
        vmax = np.maximum.reduceat(voltages, self._bus_first_node)
        vmin = np.minimum.reduceat(voltages, self._bus_first_node)
        return np.maximum(0.0, V_LOW - vmin), np.maximum(0.0, vmax - V_HIGH)

    def _voltage_reward(self, voltages: np.ndarray) -> float:
        under, over = self._violations(voltages)
        return -float(np.sum(under + over))


def make_upstream(name: str, *, upstream_scale_parsing: bool = False, **kwargs) -> PowerGymEnv:
    """An env from one of upstream's names (``"13Bus"``, ``"34Bus_cbat"``, ``"123Bus_soc_s1.5"``, ...).

    Extra keyword arguments go to :class:`PowerGymEnv` (e.g. ``data_dir``, ``dss_control``).
    """
    spec = parse_upstream_name(name)
    if upstream_scale_parsing:
        scale = upstream_scale(name)
        if scale is None:
            spec.pop("scale", None)
        else:
            spec["scale"] = scale
    spec.update(kwargs)
    return PowerGymEnv(**spec)

"""One OpenDSS engine context per environment: compile, device access, solve, read-back.

PowerGym drives the module-level singleton engine and lets ``compile`` change the process's working
directory (docs/powergym.md, Parallel envs). Here every :class:`Circuit` owns its own DSS C-API context
(``DSS.NewContext()``) with ``AllowChangeDir`` off, so several circuits live in one process and the
working directory never changes.

The master file is never modified and nothing is written next to it: the master's
``redirect loadshape.dss`` line (which in PowerGym points at a file the env writes into the data
folder) is replaced, in memory, by one ``New Loadshape`` command per load, and the 24 multipliers of
the chosen profile are written through the API (``LoadShapes.Pmult``).
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

try:  # the optional dependency of the ``powergym`` extra
    from dss import DSS as _DSS_ROOT
    from dss import DSSException
except ImportError:  # pragma: no cover - exercised only without the extra
    _DSS_ROOT = None

    class DSSException(Exception):  # type: ignore[no-redef]
        """Placeholder so that ``except DSSException`` works without dss-python."""


#: The commands PowerGym issues after ``compile <master>`` on every reset (docs/powergym.md, Faithfulness).
_AFTER_COMPILE = (
    "Set Maxiterations=50",
    "Set Maxcontroliter=100",
    "vsource.source.enabled=yes",
    "batchedit load..* enabled=yes",
)

REG_MIN_TAP = 0.9
REG_MAX_TAP = 1.1
REG_NUM_TAPS = 32
#: PowerGym's tap step, computed with its exact float expression (docs/powergym.md, Spaces).
REG_TAP_STEP = (REG_MAX_TAP - REG_MIN_TAP) / REG_NUM_TAPS

_REDIRECT_LOADSHAPE = re.compile(r"^\s*redirect\s+loadshape\.dss\b", re.IGNORECASE)


def new_context():
    """A fresh, independent OpenDSS engine that never changes the process's working directory."""
    if _DSS_ROOT is None:
        raise ImportError("the PowerGym environments need dss-python: pip install 'sb3-intsac[powergym]'")
    ctx = _DSS_ROOT.NewContext()
    ctx.AllowChangeDir = False
    ctx.AllowForms = False
    ctx.AdvancedTypes = False  # keep Losses/TotalPower as real arrays (not complex numbers)
    return ctx


def master_commands(master_path: Path, load_names: Sequence[str]) -> list[str]:
    """The master file as a list of OpenDSS commands, with the loadshape redirect done in memory.

    Block comments (a line starting with ``/*`` up to the line holding ``*/``) are dropped the way
    OpenDSS's own file reader drops them; everything else is passed through unchanged, so the
    nested ``redirect`` files are still read by OpenDSS itself.
    """
    commands: list[str] = []
    in_block_comment = False
    found_redirect = False
    for line in master_path.read_text(encoding="latin-1").splitlines():
        stripped = line.strip()
        if not in_block_comment and stripped.startswith("/*"):
            in_block_comment = True
        if in_block_comment:
            if "*/" in stripped:
                in_block_comment = False
            continue
        if _REDIRECT_LOADSHAPE.match(line):
            found_redirect = True
            # the multipliers must be allocated here (OpenDSS reads them when loads are enabled);
            # the profile's values are written through the API before any solve
            ones = " ".join(["1"] * 24)
            commands.extend(f"New Loadshape.loadshape_{name} npts=24 sinterval=3600 mult=({ones})" for name in load_names)
            continue
        commands.append(line)
    if not found_redirect:
        raise ValueError(f"{master_path} has no 'redirect loadshape.dss' line; it is not a PowerGym *_daily master")
    return commands


@dataclass(frozen=True)
class BatterySpec:
    """One row of a system's ``Battery.csv``."""

    name: str
    max_kw: float
    pf: float
    max_kwh: float
    initial_kwh: float


def read_battery_csv(path: Path) -> dict[str, BatterySpec]:
    rows = path.read_text(encoding="utf-8").split()
    header = rows[0].split(",")
    if header != ["name", "max_kw", "pf", "max_kwh", "initial_kwh"]:
        raise ValueError(f"{path}: unexpected header {header}")
    specs = {}
    for row in rows[1:]:
        name, max_kw, pf, max_kwh, initial_kwh = row.split(",")
        specs[name.lower()] = BatterySpec(name.lower(), float(max_kw), float(pf), float(max_kwh), float(initial_kwh))
    return specs


class Circuit:
    """A compiled PowerGym circuit in its own OpenDSS context.

    :param master_path: the system's ``*_daily.dss`` master file
    :param load_names: the daily loads, in profile-column order (their loadshapes are ``loadshape_<name>``)
    :param batteries: ``Battery.csv`` rows by lower-cased generator name
    :param dss_control: leave OpenDSS's own RegControls/CapControls active (PowerGym's ``dss_act``)
    """

    def __init__(
        self,
        master_path: Path,
        load_names: Sequence[str],
        batteries: dict[str, BatterySpec],
        dss_control: bool = False,
    ):
        self.master_path = Path(master_path)
        self.load_names = list(load_names)
        self.dss_control = dss_control
        self._commands = master_commands(self.master_path, self.load_names)
        self.dss = new_context()
        self._lib = self.dss._lib
        self.compile()

        c = self.dss.ActiveCircuit
        # devices in the order OpenDSS enumerates them, as upstream (docs/powergym.md, Spaces)
        self.cap_names = list(c.Capacitors.AllNames) if c.Capacitors.Count else []
        regulated = set()
        i = c.RegControls.First
        while i:
            regulated.add(c.RegControls.Transformer.lower())
            i = c.RegControls.Next
        self.reg_names = [n for n in c.Transformers.AllNames if n.lower() in regulated]
        gen_names = list(c.Generators.AllNames) if c.Generators.Count else []
        self.bat_names = [n for n in gen_names if n.lower() in batteries]
        self.batteries = [batteries[n.lower()] for n in self.bat_names]
        self._cap_idx = [self._index(c.Capacitors, n) for n in self.cap_names]
        self._reg_idx = [self._index(c.Transformers, n) for n in self.reg_names]
        self._bat_idx = [self._index(c.Generators, n) for n in self.bat_names]
        self._bat_elements = [f"Generator.{n}" for n in self.bat_names]
        for k, name in zip(self._bat_idx, self._bat_elements):
            c.Generators.idx = k
            if c.ActiveCktElement.Name.lower() != name.lower():  # pragma: no cover - engine contract
                raise RuntimeError(f"OpenDSS did not activate {name} through Generators.idx")
        self._reg_wdg = []
        for k in self._reg_idx:
            c.Transformers.idx = k
            self._reg_wdg.append(c.Transformers.Wdg)  # the active winding after definition, as upstream reads it

        # loadshapes by load, in load-name order
        shape_names = {n.lower(): k for k, n in enumerate(c.LoadShapes.AllNames)}
        missing = [n for n in self.load_names if f"loadshape_{n}".lower() not in shape_names]
        if missing:
            raise ValueError(f"{self.master_path}: no loadshape for loads {missing[:5]}")
        self._shape_idx = [shape_names[f"loadshape_{n}".lower()] + 1 for n in self.load_names]

        # bus / node layout of the voltage block (docs/powergym.md, Spaces): buses in AllBusNames order, nodes sorted
        self.bus_names = list(c.AllBusNames)
        bus_pos = {b: k for k, b in enumerate(self.bus_names)}
        node_names = list(c.AllNodeNames)
        keys = []
        for k, node in enumerate(node_names):
            bus, _, num = node.rpartition(".")
            keys.append((bus_pos[bus], int(num), k))
        keys.sort()
        self._node_order = np.array([k for _, _, k in keys], dtype=np.intp)
        self.node_bus = np.array([b for b, _, _ in keys], dtype=np.intp)
        self.bus_nnodes = np.bincount(self.node_bus, minlength=len(self.bus_names))
        self.bus_first_node = np.concatenate([[0], np.cumsum(self.bus_nnodes)[:-1]]).astype(np.intp)
        self.num_nodes = len(node_names)

    @staticmethod
    def _index(collection, name: str) -> int:
        collection.Name = name
        return collection.idx

    # ------------------------------------------------------------------ compile and reset
    def compile(self) -> None:
        """Compile the master (PowerGym's ``Circuits.compile``), with empty loadshapes."""
        self.dss.DataPath = str(self.master_path.parent)
        try:
            self.dss.Text.Commands(self._commands)
            self.dss.Text.Commands(list(_AFTER_COMPILE))
            if not self.dss_control:
                self.dss.Text.Command = "Set ControlMode = off"
        except DSSException as exc:
            raise RuntimeError(f"OpenDSS could not compile {self.master_path}: {exc}") from exc

    def set_load_profile(self, mult: np.ndarray) -> None:
        """Write one profile's multipliers, shape (n_loads, 24), into the loads' daily loadshapes."""
        shapes = self.dss.ActiveCircuit.LoadShapes
        mult = np.ascontiguousarray(mult, dtype=np.float64)
        for j, k in enumerate(self._shape_idx):
            shapes.idx = k
            shapes.Pmult = mult[j]

    def reset_regulators(self) -> None:
        """All taps to 1.1 (tap number 32) with PowerGym's tap range, on the active winding."""
        xf = self.dss.ActiveCircuit.Transformers
        for k, wdg in zip(self._reg_idx, self._reg_wdg):
            xf.idx = k
            xf.Wdg = wdg
            xf.MinTap = REG_MIN_TAP
            xf.MaxTap = REG_MAX_TAP
            xf.NumTaps = REG_NUM_TAPS
            xf.Tap = REG_MAX_TAP

    def reset_devices(self) -> None:
        """Soft reset of what a step changes: taps, capacitors, battery generators, the clock."""
        c = self.dss.ActiveCircuit
        self.reset_regulators()
        self.set_capacitors(np.ones(len(self._cap_idx), dtype=np.int64))
        gens = c.Generators
        for k in self._bat_idx:
            gens.idx = k
            gens.kW = 0.0
            gens.kvar = 0.0
        c.Solution.Hour = 0
        c.Solution.Seconds = 0.0

    def solve_no_control(self) -> bool:
        return self._solve(self.dss.ActiveCircuit.Solution.SolveNoControl)

    def solve(self) -> bool:
        """One daily-mode Solve: the clock advances one hour, then a power flow."""
        return self._solve(self.dss.ActiveCircuit.Solution.Solve)

    def _solve(self, fn) -> bool:
        try:
            fn()
        except DSSException:
            return False
        return bool(self.dss.ActiveCircuit.Solution.Converged)

    # ------------------------------------------------------------------ devices
    def set_capacitors(self, states) -> None:
        caps = self.dss.ActiveCircuit.Capacitors
        for k, s in zip(self._cap_idx, states):
            caps.idx = k
            caps.States = [int(s)]

    def set_regulators(self, tap_numbers, ratios, write_num_taps: bool = False) -> None:
        """Set each regulator's tap ratio on its active winding (chosen by :meth:`reset_regulators`).

        ``write_num_taps`` also writes the tap number into ``NumTaps`` first, as PowerGym does (B11); that
        changes no number with OpenDSS's controls off (tested bit for bit), so it is off by default.
        """
        lib = self._lib  # the context-bound C functions: one error check for the whole batch
        for k, n, r in zip(self._reg_idx, tap_numbers, ratios):
            lib.Transformers_Set_idx(k)
            if write_num_taps:
                lib.Transformers_Set_NumTaps(int(n))
            lib.Transformers_Set_Tap(float(r))
        self._check_error()

    def set_generators(self, kw, kvar) -> None:
        """Battery generators' kW then kvar (PowerGym's order)."""
        lib = self._lib
        for k, p, q in zip(self._bat_idx, kw, kvar):
            lib.Generators_Set_idx(k)
            lib.Generators_Set_kW(float(p))
            lib.Generators_Set_kvar(float(q))
        self._check_error()

    def _check_error(self) -> None:
        self.dss.ActiveCircuit.Transformers._check_for_error()

    def set_generator_kv(self, name: str, kv: float) -> None:
        gens = self.dss.ActiveCircuit.Generators
        gens.Name = name
        gens.kV = kv

    # ------------------------------------------------------------------ read-back
    def generator_powers_kw(self) -> np.ndarray:
        """``TotalPowers[0]`` of each battery generator (kW, > 0 = power into the device = charging)."""
        lib, element = self._lib, self.dss.ActiveCircuit.ActiveCktElement
        out = []
        for k in self._bat_idx:
            lib.Generators_Set_idx(k)  # also makes it the active circuit element
            out.append(element.TotalPowers[0])
        return np.array(out, dtype=np.float64)

    def node_voltages_pu(self) -> np.ndarray:
        """Per-unit node voltages in PowerGym's layout (buses in AllBusNames order, nodes sorted)."""
        return np.asarray(self.dss.ActiveCircuit.AllBusVmagPu)[self._node_order]

    def losses_kw(self) -> float:
        return self.dss.ActiveCircuit.Losses[0] / 1000.0

    def total_power_kw(self) -> float:
        return self.dss.ActiveCircuit.TotalPower[0]

    def capacitor_states(self) -> np.ndarray:
        caps = self.dss.ActiveCircuit.Capacitors
        out = []
        for k in self._cap_idx:
            caps.idx = k
            out.append(int(caps.States[0]))
        return np.array(out, dtype=np.int64)

    def regulator_taps(self) -> np.ndarray:
        xf = self.dss.ActiveCircuit.Transformers
        out = []
        for k, wdg in zip(self._reg_idx, self._reg_wdg):
            xf.idx = k
            xf.Wdg = wdg
            out.append(xf.Tap)
        return np.array(out)

    @property
    def hour(self) -> float:
        return self.dss.ActiveCircuit.Solution.dblHour

    def clock(self) -> tuple[int, float]:
        """The daily-mode clock: (hour, seconds), what the next :meth:`solve` advances from."""
        solution = self.dss.ActiveCircuit.Solution
        return int(solution.Hour), float(solution.Seconds)

    def set_clock(self, hour: int, seconds: float) -> None:
        """Set the daily-mode clock back (the inverse of :meth:`clock`)."""
        solution = self.dss.ActiveCircuit.Solution
        solution.Hour = int(hour)
        solution.Seconds = float(seconds)

    def bus_coordinates(self) -> tuple[np.ndarray, np.ndarray]:
        """(x, y) per bus in ``bus_names`` order; NaN where the data has no coordinate."""
        c = self.dss.ActiveCircuit
        xy = np.full((len(self.bus_names), 2), np.nan)
        for k in range(len(self.bus_names)):
            c.SetActiveBusi(k)
            bus = c.ActiveBus
            if bus.Coorddefined:
                xy[k] = (bus.x, bus.y)
        return xy[:, 0], xy[:, 1]

    def edges(self) -> list[tuple[int, int]]:
        """Bus-index pairs joined by a line or a transformer (for plotting)."""
        c = self.dss.ActiveCircuit
        pos = {b: k for k, b in enumerate(self.bus_names)}
        out = []
        for coll in (c.Lines, c.Transformers):
            i = coll.First
            while i:
                buses = [b.split(".")[0].lower() for b in c.ActiveCktElement.BusNames]
                for b in buses[1:]:
                    if buses[0] in pos and b in pos and buses[0] != b:
                        out.append((pos[buses[0]], pos[b]))
                i = coll.Next
        return out

    def element_bus(self, element: str, terminal: int = 0) -> int | None:
        """Index in ``bus_names`` of the bus at an element's terminal (0-based)."""
        c = self.dss.ActiveCircuit
        c.SetActiveElement(element)
        bus = c.ActiveCktElement.BusNames[terminal].split(".")[0].lower()
        return self.bus_names.index(bus) if bus in self.bus_names else None

    def device_buses(self) -> dict[str, list[int | None]]:
        """
        Index in ``bus_names`` of each device's bus, by kind, in the action's device order.

        A capacitor's bus, the bus of a regulator's second winding (the one it regulates) and a battery's (its
        generator's) bus; None where the bus is not among ``bus_names``.

        :return: ``{"cap": [...], "reg": [...], "bat": [...]}``
        """
        return {
            "cap": [self.element_bus(f"Capacitor.{n}") for n in self.cap_names],
            "reg": [self.element_bus(f"Transformer.{n}", terminal=1) for n in self.reg_names],
            "bat": [self.element_bus(f"Generator.{n}") for n in self.bat_names],
        }

    def command(self, text: str) -> None:
        self.dss.Text.Command = text

    def close(self) -> None:
        """Clear the context's circuit and free its memory."""
        try:
            self.dss.ClearAll()
        except DSSException:  # pragma: no cover
            pass

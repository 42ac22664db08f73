"""A picture of the feeder: buses coloured by voltage, device states marked (``render_mode="rgb_array"``).

Buses sit at the circuit's bus coordinates (``BusCoords`` in the data); a bus without one is placed
at the mean of its placed neighbours. The colour of a bus is its worst node voltage on a diverging
scale from 0.90 (blue) through 1.00 (white-green) to 1.10 pu (red); the colour bar marks the
0.95..1.05 pu band. Capacitors are squares (filled = closed), regulators triangles labelled with the
tap number, batteries diamonds labelled with the state of charge.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

if TYPE_CHECKING:  # pragma: no cover
    from .circuit import Circuit

WIDTH, HEIGHT = 720, 600
MARGIN = 30
BAR_W = 70
V_MIN, V_MAX = 0.90, 1.10
BACKGROUND = (255, 255, 255)
EDGE = (170, 170, 170)
TEXT = (20, 20, 20)


def voltage_colour(v: np.ndarray) -> np.ndarray:
    """RGB (uint8) per voltage: blue below 0.95, green inside the band, red above 1.05."""
    x = np.clip((np.asarray(v, dtype=float) - V_MIN) / (V_MAX - V_MIN), 0.0, 1.0)
    # anchors: 0.90 blue, 0.95 light blue, 1.00 green, 1.05 orange, 1.10 red
    xs = np.array([0.0, 0.25, 0.5, 0.75, 1.0])
    cs = np.array([[20, 40, 200], [110, 170, 240], [40, 170, 60], [245, 160, 40], [210, 20, 20]], dtype=float)
    return np.stack([np.interp(x, xs, cs[:, k]) for k in range(3)], axis=-1).astype(np.uint8)


@dataclass(frozen=True)
class FeederLayout:
    """Where a feeder is drawn: what depends on the circuit only, computed once per env."""

    points: np.ndarray  # (n_buses, 2) pixel coordinates
    edges: list[tuple[int, int]]  # bus index pairs
    devices: dict[str, list[int | None]]  # "cap", "reg", "bat": the bus of each device (None: not drawn)
    bus_first_node: np.ndarray  # index of each bus's first node in the voltage vector


def feeder_layout(circuit: Circuit) -> FeederLayout:
    """The :class:`FeederLayout` of a circuit."""
    x, y = circuit.bus_coordinates()
    xy = np.stack([x, y], axis=1)
    edges = circuit.edges()
    neighbours: list[list[int]] = [[] for _ in range(len(xy))]
    for a, b in edges:
        neighbours[a].append(b)
        neighbours[b].append(a)
    known = ~np.isnan(xy[:, 0])
    if not known.any():  # no coordinates at all: a breadth-first layered layout
        xy[:] = 0.0
        order, seen, level = [0], {0}, {0: 0}
        for u in order:
            for w in neighbours[u]:
                if w not in seen:
                    seen.add(w)
                    level[w] = level[u] + 1
                    order.append(w)
        count: dict[int, int] = {}
        for u in order:
            lv = level[u]
            xy[u] = (count.get(lv, 0), -lv)
            count[lv] = count.get(lv, 0) + 1
        known[:] = True
    for _ in range(len(xy)):
        missing = np.flatnonzero(~known)
        if len(missing) == 0:
            break
        progress = False
        for bus in missing:
            placed = [w for w in neighbours[bus] if known[w]]
            if placed:
                jitter = 0.02 * (np.nanmax(xy[:, 0]) - np.nanmin(xy[:, 0]) + 1.0)
                xy[bus] = xy[placed].mean(axis=0) + (jitter, jitter)
                known[bus] = True
                progress = True
        if not progress:
            xy[~known] = np.nanmin(xy[known], axis=0)
            known[:] = True
    lo, hi = xy.min(axis=0), xy.max(axis=0)
    span = np.where(hi - lo > 0, hi - lo, 1.0)
    w, h = WIDTH - 2 * MARGIN - BAR_W, HEIGHT - 2 * MARGIN - 30
    s = min(w / span[0], h / span[1])
    px = MARGIN + (xy[:, 0] - lo[0]) * s + (w - span[0] * s) / 2
    py = MARGIN + 30 + h - ((xy[:, 1] - lo[1]) * s + (h - span[1] * s) / 2)
    return FeederLayout(np.stack([px, py], axis=1), list(edges), circuit.device_buses(), np.asarray(circuit.bus_first_node))


def render_feeder(state: dict[str, Any], layout: FeederLayout, system: str) -> np.ndarray:
    """
    A picture of the feeder as an (HEIGHT, WIDTH, 3) uint8 image.

    :param state: the env's :meth:`~sb3_intsac.envs.powergym.PowerGymEnv.device_state`
    :param layout: the circuit's :func:`feeder_layout`
    :param system: the feeder's name, for the title
    """
    from PIL import Image, ImageDraw

    xy = layout.points
    image = Image.new("RGB", (WIDTH, HEIGHT), BACKGROUND)
    draw = ImageDraw.Draw(image)
    many = len(xy) > 500
    for a, b in layout.edges:
        draw.line([tuple(xy[a]), tuple(xy[b])], fill=EDGE, width=1 if many else 2)

    voltages = state["voltages"]
    first = layout.bus_first_node
    vmax = np.maximum.reduceat(voltages, first)
    vmin = np.minimum.reduceat(voltages, first)
    worst = np.where(np.abs(vmax - 1.0) >= np.abs(vmin - 1.0), vmax, vmin)
    colours = voltage_colour(worst)
    r = 1.5 if many else 5
    order = np.argsort(np.abs(worst - 1.0))  # worst buses drawn last, on top
    for k in order:
        x, y = xy[k]
        draw.ellipse([x - r, y - r, x + r, y + r], fill=tuple(int(c) for c in colours[k]))

    devices = layout.devices
    d = 6
    stacked: dict[tuple, int] = {}

    def place(kind: str, bus: int, offset) -> np.ndarray:
        """Position of a device marker; several devices at one bus are set side by side."""
        n = stacked.get((kind, bus), 0)
        stacked[(kind, bus)] = n + 1
        return xy[bus] + offset + (n * (2 * d + 6) * (1 if offset[0] > 0 else -1), 0)

    for k, bus in enumerate(devices["cap"]):
        if bus is None:
            continue
        x, y = place("cap", bus, (8, -8))
        closed = bool(state["capacitors"][k])
        draw.rectangle([x - d, y - d, x + d, y + d], outline=TEXT, fill=TEXT if closed else BACKGROUND, width=2)
    for k, bus in enumerate(devices["reg"]):
        if bus is None:
            continue
        x, y = place("reg", bus, (-8, -8))
        draw.polygon([(x, y - d - 1), (x - d, y + d), (x + d, y + d)], outline=TEXT, fill=(250, 230, 90))
        draw.text((x - d - 2, y + d + 1), str(int(state["taps"][k])), fill=TEXT)
    for k, bus in enumerate(devices["bat"]):
        if bus is None:
            continue
        x, y = place("bat", bus, (8, 8))
        draw.polygon([(x, y - d - 2), (x + d + 2, y), (x, y + d + 2), (x - d - 2, y)], outline=TEXT, fill=(150, 90, 200))
        draw.text((x + d + 3, y - 5), f"{state['battery_soc'][k]:.2f}", fill=TEXT)

    # colour bar with the 0.95..1.05 band
    bx0, by0, by1 = WIDTH - BAR_W + 10, MARGIN + 40, HEIGHT - MARGIN - 20
    for row in range(by0, by1 + 1):
        v = V_MAX - (row - by0) / (by1 - by0) * (V_MAX - V_MIN)
        draw.line([(bx0, row), (bx0 + 16, row)], fill=tuple(int(c) for c in voltage_colour(np.asarray(v))))
    for v in (V_MIN, 0.95, 1.0, 1.05, V_MAX):
        tick = by0 + (V_MAX - v) / (V_MAX - V_MIN) * (by1 - by0)
        width = 2 if v in (0.95, 1.05) else 1
        draw.line([(bx0 - 3, tick), (bx0 + 19, tick)], fill=TEXT, width=width)
        draw.text((bx0 + 22, tick - 6), f"{v:.2f}", fill=TEXT)
    draw.rectangle(
        [
            bx0,
            by0 + (V_MAX - 1.05) / (V_MAX - V_MIN) * (by1 - by0),
            bx0 + 16,
            by0 + (V_MAX - 0.95) / (V_MAX - V_MIN) * (by1 - by0),
        ],
        outline=TEXT,
        width=2,
    )
    draw.text((bx0 - 6, by0 - 16), "V (pu)", fill=TEXT)

    in_band = np.mean((vmax <= 1.05) & (vmin >= 0.95))
    title = (
        f"PowerGym {system}  hour {state['hour']}  profile {state['load_profile']}  "
        f"buses in 0.95-1.05 pu: {100 * in_band:.0f}%"
    )
    draw.text((MARGIN, 10), title, fill=TEXT)
    legend = "square: capacitor (filled = closed)   triangle: regulator (tap 0-32)   diamond: battery (SOC)"
    draw.text((MARGIN, HEIGHT - 16), legend, fill=TEXT)
    return np.asarray(image, dtype=np.uint8)

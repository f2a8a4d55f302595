"""The grid scenes: a city (``urban``) and an underground car park (``corridor``).

Each layout places its geometry around the lane grid its ``RoadNetwork``
drives on, with the clearances the route planner relies on: nothing within
the road (urban: 5 m either side of the centre line, parked cars at 2.6 m
and beyond and never within 16 m of an intersection; car park: 3.25 m
either side of an aisle's centre line).  ``tests/simulate`` checks the
clearance independently against ``world.ply``.  The lane scenes (tunnels, a
hallway) are in ``lane_layouts.py``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from itertools import pairwise

import numpy as np
from hybridnav.datasets.simulate.route import Lane, RoadNetwork, random_sway
from hybridnav.datasets.simulate.scene import MeshBuilder

BODY_HEIGHT = 0.9
"""Height of the body (IMU) origin above the road: camera at 1.4 m, laser at ~1.26 m."""

URBAN_LINES = (0.0, 80.0, 160.0, 240.0)
URBAN_KERB = 5.0
"""Kerb distance from a street's centre line (road 10 m wide)."""
URBAN_SIDEWALK = 3.0
URBAN_MARGIN = 45.0

PARK_LINES_X = (0.0, 30.0, 60.0)
PARK_LINES_Y = (0.0, 16.5, 33.0)
PARK_AISLE = 3.25
"""Half width of a car-park aisle."""
PARK_CEILING = 2.6


@dataclass(frozen=True)
class Layout:
    mesh: MeshBuilder
    roads: RoadNetwork | Lane
    light: Callable[[np.ndarray], np.ndarray]
    """Lighting gain of a surface from its unit normal, (N, 3) -> (N,)."""
    sky: float
    satellites_visible: bool


def _car(mb: MeshBuilder, rng: np.random.Generator, x: float, y: float, along_x: bool) -> None:
    """A parked car: a body box and a narrower cabin, 4.4 × 1.8 × 1.45 m."""
    gain = float(rng.uniform(0.35, 1.2))
    half = np.array([2.2, 0.9]) if along_x else np.array([0.9, 2.2])
    cab = np.array([1.2, 0.8]) if along_x else np.array([0.8, 1.2])
    shift = np.array([-0.2, 0.0]) if along_x else np.array([0.0, -0.2])
    c = np.array([x, y])
    offset = float(rng.uniform(0.0, 3.0))
    mb.box([*(c - half), 0.2], [*(c + half), 1.0], "car", gain, offset)
    mb.box([*(c + shift - cab), 1.0], [*(c + shift + cab), 1.45], "car", 0.5 * gain, offset)


def _buildings(
    mb: MeshBuilder,
    rng: np.random.Generator,
    lo: float,
    hi: float,
    line: float,
    axis: int,
    sign: int,
    room: float,
) -> None:
    """Buildings along one block side, from ``lo`` to ``hi`` along ``axis`` (0: x, 1: y).

    Their fronts stand on ``line`` (a coordinate of the other axis) give or take a small
    setback, and they extend ``sign`` (±1) into the block, at most ``room`` deep.
    """
    u = lo
    while u < hi - 4.0:
        width = float(min(rng.uniform(8.0, 20.0), hi - u))
        if hi - (u + width) < 5.0:
            width = hi - u
        depth = float(min(rng.uniform(10.0, 16.0), room))
        front = line + sign * float(rng.uniform(0.0, 0.8))
        back = front + sign * depth
        height = float(rng.uniform(6.0, 28.0))
        a, b = sorted((front, back))
        material = str(rng.choice(["brick", "plaster", "glass"], p=[0.4, 0.4, 0.2]))
        gain, offset = float(rng.uniform(0.75, 1.1)), float(rng.uniform(0.0, 6.0))
        if axis == 0:
            mb.box([u, a, 0.0], [u + width, b, height], material, gain, offset)
        else:
            mb.box([a, u, 0.0], [b, u + width, height], material, gain, offset)
        u += width


def _block(
    mb: MeshBuilder,
    rng: np.random.Generator,
    x0: float,
    x1: float,
    y0: float,
    y1: float,
    sides: str,
) -> None:
    """A pavement slab (kerb 15 cm) with buildings along the given sides (of 'SNWE')."""
    mb.box([x0, y0, 0.0], [x1, y1, 0.15], "paving", float(rng.uniform(0.85, 1.0)))
    s = URBAN_SIDEWALK
    room_y, room_x = 0.5 * (y1 - y0) - s, 0.5 * (x1 - x0) - s
    if "S" in sides:
        _buildings(mb, rng, x0 + s, x1 - s, y0 + s, 0, +1, room_y)
    if "N" in sides:
        _buildings(mb, rng, x0 + s, x1 - s, y1 - s, 0, -1, room_y)
    lo = y0 + s + (16.0 if "S" in sides else 0.0)
    hi = y1 - s - (16.0 if "N" in sides else 0.0)
    if "W" in sides:
        _buildings(mb, rng, lo, hi, x0 + s, 1, +1, room_x)
    if "E" in sides:
        _buildings(mb, rng, lo, hi, x1 - s, 1, -1, room_x)


def _street_furniture(
    mb: MeshBuilder, rng: np.random.Generator, a: float, b: float, line: float, along_x: bool
) -> None:
    """Parked cars, lamp posts and bins along one street segment between nodes a and b."""

    def place(u: float, lateral: float) -> tuple[float, float]:
        return (u, line + lateral) if along_x else (line + lateral, u)

    for side in (-1.0, 1.0):
        for u in np.arange(a + 16.0, b - 16.0 + 1e-9, 6.5):
            if rng.uniform() < 0.55:
                _car(mb, rng, *place(float(u + rng.uniform(-0.6, 0.6)), side * 3.5), along_x)
        u = a + 10.0 + float(rng.uniform(0.0, 6.0))
        while u < b - 10.0:
            mb.prism(*place(u, side * 5.5), 0.1, 0.0, 6.0, "pole", float(rng.uniform(0.6, 1.0)))
            if rng.uniform() < 0.3:
                x, y = place(u + 1.5, side * 6.2)
                mb.box([x - 0.25, y - 0.25, 0.15], [x + 0.25, y + 0.25, 1.05], "concrete", 0.7)
            u += float(rng.uniform(15.0, 21.0))


def urban(rng: np.random.Generator) -> Layout:
    """A 4 × 4 grid of 10 m wide streets 80 m apart, lined with buildings, lamp posts,
    bins and parked cars; the outermost streets have buildings on their outer side too."""
    mb = MeshBuilder()
    lines, k, m = URBAN_LINES, URBAN_KERB, URBAN_MARGIN
    lo, hi = lines[0] - m, lines[-1] + m
    mb.quad_z(lo, lo, hi, hi, 0.0, "asphalt")
    for i in range(len(lines) - 1):
        for j in range(len(lines) - 1):
            _block(mb, rng, lines[i] + k, lines[i + 1] - k, lines[j] + k, lines[j + 1] - k, "SNWE")
    _block(mb, rng, lo, lines[0] - k, lo, hi, "E")
    _block(mb, rng, lines[-1] + k, hi, lo, hi, "W")
    _block(mb, rng, lines[0] - k, lines[-1] + k, lo, lines[0] - k, "N")
    _block(mb, rng, lines[0] - k, lines[-1] + k, lines[-1] + k, hi, "S")
    for line in lines:
        for a, b in pairwise(lines):
            _street_furniture(mb, rng, a, b, line, along_x=True)
            _street_furniture(mb, rng, a, b, line, along_x=False)
    sun = np.array([0.35, -0.45, 0.82]) / np.linalg.norm([0.35, -0.45, 0.82])
    roads = RoadNetwork(
        lines_x=lines,
        lines_y=lines,
        turn_radius=9.0,
        cruise_speed=(7.0, 12.0),
        turn_speed=4.5,
        through_speed=8.0,
        max_accel=2.0,
        stop_probability=0.3,
        stop_duration=(2.0, 6.0),
        sway=random_sway(rng, BODY_HEIGHT, 10.0),
    )
    return Layout(
        mesh=mb,
        roads=roads,
        light=lambda n: 0.5 + 0.5 * np.maximum(n @ sun, 0.0),
        sky=0.85,
        satellites_visible=True,
    )


def corridor(rng: np.random.Generator) -> Layout:
    """An underground car park: three aisles along x crossed by three along y, rows of
    parking bays (70 % taken) with pillars at the bay fronts and backs, ceiling beams,
    a 2.6 m ceiling with lamp panels and walls with a painted band."""
    mb = MeshBuilder()
    x_lo, x_hi = PARK_LINES_X[0] - 4.5, PARK_LINES_X[-1] + 4.5
    y_lo, y_hi = PARK_LINES_Y[0] - PARK_AISLE - 5.0, PARK_LINES_Y[-1] + PARK_AISLE + 5.0
    h = PARK_CEILING
    mb.quad_z(x_lo, y_lo, x_hi, y_hi, 0.0, "floor")
    mb.box([x_lo, y_lo, h], [x_hi, y_hi, h + 0.3], "ceiling")
    for lo, hi in (
        ([x_lo - 0.3, y_lo, 0], [x_lo, y_hi, h]),
        ([x_hi, y_lo, 0], [x_hi + 0.3, y_hi, h]),
        ([x_lo, y_lo - 0.3, 0], [x_hi, y_lo, h]),
        ([x_lo, y_hi, 0], [x_hi, y_hi + 0.3, h]),
    ):
        mb.box(lo, hi, "wall", 0.9, float(rng.uniform(0.0, 6.0)))
    rows = [(y_lo, PARK_LINES_Y[0] - PARK_AISLE)]
    for a, b in pairwise(PARK_LINES_Y):
        mid = 0.5 * (a + b)
        rows += [(a + PARK_AISLE, mid), (mid, b - PARK_AISLE)]
    rows.append((PARK_LINES_Y[-1] + PARK_AISLE, y_hi))
    pillar_x: list[float] = []
    for a in PARK_LINES_X[:-1]:
        start = a + PARK_AISLE + 0.5
        for i in range(9):
            for r0, r1 in rows:
                if rng.uniform() < 0.7:
                    _car(mb, rng, start + 2.5 * i + 1.25, 0.5 * (r0 + r1), along_x=False)
        pillar_x += [start + 7.5 * k for k in range(4)]
    for x in pillar_x:
        for y in sorted({r for row in rows for r in row} - {y_lo, y_hi}):
            gain = float(rng.uniform(0.8, 1.0))
            mb.box(
                [x - 0.3, y - 0.3, 0.0],
                [x + 0.3, y + 0.3, h],
                "concrete",
                gain,
                float(rng.uniform(0.0, 6.0)),
            )
        mb.box([x - 0.2, y_lo, h - 0.3], [x + 0.2, y_hi, h], "concrete", 0.8)
    roads = RoadNetwork(
        lines_x=PARK_LINES_X,
        lines_y=PARK_LINES_Y,
        turn_radius=4.0,
        cruise_speed=(2.0, 4.0),
        turn_speed=1.8,
        through_speed=3.0,
        max_accel=1.0,
        stop_probability=0.3,
        stop_duration=(2.0, 5.0),
        sway=random_sway(rng, BODY_HEIGHT, 3.0, scale=0.5),
    )
    return Layout(
        mesh=mb,
        roads=roads,
        light=lambda n: 0.78 + 0.08 * n[:, 0] + 0.05 * n[:, 1] + 0.1 * n[:, 2],
        sky=0.0,
        satellites_visible=False,
    )

"""Lane scenes where a horizontal laser sees no motion: road tunnels and a long hallway.

A tunnel (10 m wide, 6 m high, smooth walls, open at both ends) runs straight
(``tunnel``) or meanders gently (``curved_tunnel``: the curvature a sinusoid of
the arc length, at most 1/600 m⁻¹, so the heading swings ±23° over 1.5 km); the
``hallway`` is an indoor corridor 3 m wide and 2.8 m high.  Along the lane the
laser's scan is two parallel (or concentric) wall traces: ICP cannot tell where
along the lane it is, while the camera sees textured walls, floor and ceiling.
The lane is as long as the drive needs plus ``END_MARGIN_M`` at either end, more
than the laser's 30 m range, so no end wall ever gives the axis away.

The walls are chains of flat panels (``PANEL_M`` long) whose texture coordinate
runs on along the chain, so a curved wall shows no seams.  ``LaneFeatures``
adds, every ``spacing_m``: lamps above the laser's plane (camera only) or niches
down to the floor (emergency niches, doorways), which the laser does see.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from itertools import pairwise

import numpy as np
from hybridnav.datasets.simulate.route import Lane, random_sway
from hybridnav.datasets.simulate.scene import LaneFeatures, MeshBuilder
from hybridnav.datasets.simulate.scene_layouts import BODY_HEIGHT, Layout

END_MARGIN_M = 45.0
"""Lane beyond either end of the drive: farther than the laser reaches (30 m)."""
STEP_M = 0.1
"""Spacing of the centre-line samples the walls are interpolated from."""
FEATURE_KINDS = ("none", "lamps", "niches")


@dataclass(frozen=True)
class LaneShape:
    """Cross-section, bend and driving of one lane scene."""

    half_width: float
    height: float
    max_curvature: float
    """Peak curvature of the sinusoidal bend, 1/m (0: straight)."""
    bend_period_m: float
    panel_m: float
    wall: str
    floor: str
    ceiling: str
    niche: tuple[float, float, float]
    """Width along the lane, depth into the wall, height of a niche, m."""
    lamp: tuple[float, float, float]
    """Length along the lane, height of its lower edge, its height, m (a lamp on the
    ceiling when its lower edge is the ceiling)."""
    cruise_speed: tuple[float, float]
    stretch_m: tuple[float, float]
    weave_m: float
    weave_period_m: tuple[float, float]
    max_accel: float
    sway_speed: float
    sway_scale: float


TUNNEL = LaneShape(
    half_width=5.0,
    height=6.0,
    max_curvature=0.0,
    bend_period_m=1500.0,
    panel_m=4.0,
    wall="wall",
    floor="asphalt",
    ceiling="concrete",
    niche=(4.0, 1.5, 2.5),
    lamp=(1.2, 4.6, 0.3),
    cruise_speed=(3.5, 8.5),
    stretch_m=(80.0, 250.0),
    weave_m=0.5,
    weave_period_m=(60.0, 150.0),
    max_accel=1.5,
    sway_speed=8.0,
    sway_scale=1.0,
)
SHAPES = {
    "tunnel": TUNNEL,
    "curved_tunnel": replace(TUNNEL, max_curvature=1.0 / 600.0),
    "hallway": LaneShape(
        half_width=1.5,
        height=2.8,
        max_curvature=0.0,
        bend_period_m=1.0,
        panel_m=2.0,
        wall="plaster",
        floor="floor",
        ceiling="ceiling",
        niche=(1.0, 0.25, 2.1),
        lamp=(1.2, 2.8, 0.0),
        cruise_speed=(0.8, 1.6),
        stretch_m=(20.0, 60.0),
        weave_m=0.15,
        weave_period_m=(15.0, 40.0),
        max_accel=0.5,
        sway_speed=1.5,
        sway_scale=0.3,
    ),
}
"""The lane scenes by name (``navigation_options.LANE_SCENES`` lists the same names)."""


class _CentreLine:
    """The lane's centre line c(s) on the ground and its left normal n(s), by arc length."""

    def __init__(self, shape: LaneShape, length: float) -> None:
        self.s = np.arange(0.0, length + STEP_M, STEP_M)
        k = shape.max_curvature * np.sin(2.0 * np.pi * self.s / shape.bend_period_m)
        heading = np.concatenate([[0.0], np.cumsum(0.5 * (k[1:] + k[:-1]) * STEP_M)])
        step = np.column_stack([np.cos(heading), np.sin(heading)])
        self.xy = np.concatenate([[[0.0, 0.0]], np.cumsum(0.5 * (step[1:] + step[:-1]), 0)])
        self.xy[1:] *= STEP_M
        self.heading = heading

    def at(self, s: np.ndarray, offset: float, z: float) -> np.ndarray:
        """Points ``offset`` metres left of the centre line at arc lengths ``s``, height z."""
        s = np.atleast_1d(np.asarray(s, float))
        x, y = np.interp(s, self.s, self.xy[:, 0]), np.interp(s, self.s, self.xy[:, 1])
        h = np.interp(s, self.s, self.heading)
        return np.column_stack([x - offset * np.sin(h), y + offset * np.cos(h), np.full_like(x, z)])


def _wall_offset(corners: np.ndarray, toward: np.ndarray, u_start: float) -> float:
    """The texture offset that makes a wall panel's u coordinate start at ``u_start`` at its
    first corner: ``u = e_u · p + offset`` with ``e_u`` the horizontal tangent of the
    panel's facing normal (``scene._texture_table``)."""
    n = np.cross(corners[1] - corners[0], corners[2] - corners[0])
    if n @ (toward - corners.mean(axis=0)) < 0.0:
        n = -n
    e_u = np.array([-n[1], n[0], 0.0]) / max(float(np.hypot(n[0], n[1])), 1e-12)
    along = np.sign(e_u @ (corners[1] - corners[0])) or 1.0
    return float(along * u_start - e_u @ corners[0])


def _stations(length: float, shape: LaneShape, features: LaneFeatures) -> list[tuple]:
    """Wall intervals ``(s0, s1, niche)`` along the lane: panels of ``panel_m``, cut at the
    niches' edges."""
    cuts = set(np.arange(0.0, length, shape.panel_m).tolist()) | {length}
    niches: list[tuple[float, float]] = []
    if features.kind == "niches":
        w = shape.niche[0]
        for m in np.arange(0.5 * features.spacing_m, length - w, features.spacing_m):
            niches.append((float(m - 0.5 * w), float(m + 0.5 * w)))
            cuts |= {niches[-1][0], niches[-1][1]}
    edges = sorted(cuts)
    out = []
    for a, b in pairwise(edges):
        inside = any(lo <= 0.5 * (a + b) <= hi for lo, hi in niches)
        out.append((a, b, inside))
    return out


def _walls(mb: MeshBuilder, line: _CentreLine, shape: LaneShape, stations, gain: float) -> None:
    """Both walls, their niches, and the floor and ceiling (panel by panel)."""
    hw, h = shape.half_width, shape.height
    _, depth, nh = shape.niche
    u = {1.0: 0.0, -1.0: 0.0}
    for a, b in [(a, b) for a, b, _ in stations]:
        mid = line.at(0.5 * (a + b), 0.0, 0.5 * h)[0]
        floor = np.vstack([line.at([a, b], -hw - depth, 0.0), line.at([b, a], hw + depth, 0.0)])
        mb.panel(floor, mid, shape.floor)
        ceiling = np.vstack([line.at([a, b], -hw, h), line.at([b, a], hw, h)])
        mb.panel(ceiling, mid, shape.ceiling)
    for a, b, niche in stations:
        mid = line.at(0.5 * (a + b), 0.0, 0.5 * h)[0]
        for side in (1.0, -1.0):
            d = side * hw
            lo = nh if niche else 0.0
            corners = np.vstack([line.at([a, b], d, lo), line.at([b, a], d, h)])
            mb.panel(corners, mid, shape.wall, gain, _wall_offset(corners, mid, u[side]))
            u[side] += float(np.linalg.norm(corners[1] - corners[0]))
            if niche:
                _niche(mb, line, shape, a, b, side, gain)


def _niche(
    mb: MeshBuilder, line: _CentreLine, shape: LaneShape, a: float, b: float, side: float, gain
) -> None:
    """A recess into one wall between arc lengths a and b: back, two sides and a top."""
    hw, (_, depth, nh) = shape.half_width, shape.niche
    d0, d1 = side * hw, side * (hw + depth)
    inside = line.at(0.5 * (a + b), side * (hw + 0.5 * depth), 0.5 * nh)[0]
    back = np.vstack([line.at([a, b], d1, 0.0), line.at([b, a], d1, nh)])
    mb.panel(back, inside, shape.wall, gain)
    for s in (a, b):
        p0, p1 = line.at(s, d0, 0.0)[0], line.at(s, d1, 0.0)[0]
        up = np.array([0.0, 0.0, nh])
        mb.panel(np.vstack([p0, p1, p1 + up, p0 + up]), inside, shape.wall, gain)
    top = np.vstack([line.at([a, b], d0, nh), line.at([b, a], d1, nh)])
    mb.panel(top, inside, shape.ceiling, gain)


def _lamps(mb: MeshBuilder, line: _CentreLine, shape: LaneShape, length: float, spacing: float):
    """Bright lamp panels every ``spacing`` metres: on both walls above the laser's plane
    (tunnel), or along the ceiling's centre (hallway)."""
    size, z0, tall = shape.lamp
    on_ceiling = z0 >= shape.height
    for m in np.arange(0.5 * spacing, length - size, spacing):
        a, b = m - 0.5 * size, m + 0.5 * size
        axis = line.at(m, 0.0, 0.5 * shape.height)[0]
        if on_ceiling:
            z = shape.height - 0.02
            lamp = np.vstack([line.at([a, b], -0.2, z), line.at([b, a], 0.2, z)])
            mb.panel(lamp, axis, "ceiling", 1.6)
            continue
        for side in (1.0, -1.0):
            d = side * (shape.half_width - 0.02)
            lamp = np.vstack([line.at([a, b], d, z0), line.at([b, a], d, z0 + tall)])
            mb.panel(lamp, axis, "ceiling", 1.6)


def lane_layout(
    kind: str, rng: np.random.Generator, duration_s: float, features: LaneFeatures
) -> Layout:
    """The lane scene ``kind``, long enough for a drive of ``duration_s`` seconds."""
    shape = SHAPES[kind]
    if features.kind not in FEATURE_KINDS:
        raise KeyError(features.kind)
    drive = (duration_s + 30.0) * shape.cruise_speed[1] + shape.stretch_m[1]
    length = drive + 2.0 * END_MARGIN_M
    line = _CentreLine(shape, length)
    mb = MeshBuilder()
    _walls(mb, line, shape, _stations(length, shape, features), float(rng.uniform(0.8, 1.0)))
    if features.kind == "lamps":
        _lamps(mb, line, shape, length, features.spacing_m)
    inside = (line.s >= END_MARGIN_M) & (line.s <= length - END_MARGIN_M)
    centre = line.xy[inside][:: round(0.5 / STEP_M)]
    lane = Lane(
        centre=centre,
        cruise_speed=shape.cruise_speed,
        stretch_m=shape.stretch_m,
        weave_m=shape.weave_m,
        weave_period_m=shape.weave_period_m,
        max_accel=shape.max_accel,
        stop_probability=0.15,
        stop_duration=(2.0, 5.0),
        sway=random_sway(rng, BODY_HEIGHT, shape.sway_speed, scale=shape.sway_scale),
    )
    return Layout(
        mesh=mb,
        roads=lane,
        light=lambda n: 0.8 + 0.06 * n[:, 0] + 0.04 * n[:, 1] + 0.1 * n[:, 2],
        sky=0.0,
        satellites_visible=False,
    )

"""Plan a drive through a scene's road network: a random walk turned into a smooth trajectory.

The network is a grid of lanes (street centre lines, parking aisles) whose
crossings are intersections.  The vehicle drives on the centre line, never
makes a U-turn, and at every intersection goes straight or turns left or
right (never off the grid).  A 90° turn is a curve whose curvature rises
and falls smoothly (a smoothed clothoid pair), so the lateral acceleration
has no jumps.  Speeds: a random cruise speed per street, the turn speed in
turns, and stops before some intersections; the speed plan respects an
acceleration limit with forward and backward passes, as a driver who sees
the next intersection coming.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hybridnav.datasets.simulate.trajectory import (
    PEAK_SLOPE,
    PlanarPath,
    SpeedProfile,
    Sway,
    VehicleTrajectory,
)
from scipy.integrate import cumulative_trapezoid
from scipy.interpolate import make_interp_spline

SAMPLE_SPACING = 0.5
"""Metres between the route samples the path spline interpolates."""

START_STILL_S = 2.0
"""With a start at rest, the vehicle stands still this long first (so an estimator can
initialise); a moving start has no standing phase (``plan_drive(moving_start=True)``)."""

MIN_TRANSITION_S = 1.5
"""Shortest speed transition: keeps the jerk of small speed changes bounded."""

_DIRECTIONS = np.array([[1.0, 0.0], [0.0, 1.0], [-1.0, 0.0], [0.0, -1.0]])
"""Headings 0..3 = +x, +y, −x, −y; +1 is a left turn."""


@dataclass(frozen=True)
class RoadNetwork:
    """Where and how a vehicle may drive in a scene."""

    lines_x: tuple[float, ...]
    """x of the lanes that run along y (increasing)."""
    lines_y: tuple[float, ...]
    """y of the lanes that run along x (increasing)."""
    turn_radius: float
    """Smallest radius of a turn's curve, m."""
    cruise_speed: tuple[float, float]
    """Range of the cruise speed drawn for each street, m/s."""
    turn_speed: float
    through_speed: float
    """Speed limit while crossing an intersection straight on."""
    max_accel: float
    """Peak longitudinal acceleration of a speed change, m/s²."""
    stop_probability: float
    stop_duration: tuple[float, float]
    sway: Sway


@dataclass(frozen=True)
class Lane:
    """One long lane without intersections (a tunnel, a corridor): the vehicle drives its
    centre line from one end, weaving gently across it, at a cruise speed drawn anew for
    every stretch, with a stop now and then."""

    centre: np.ndarray
    """(M, 2) the centre line, sampled every ``SAMPLE_SPACING`` metres or closer."""
    cruise_speed: tuple[float, float]
    stretch_m: tuple[float, float]
    """Range of the length of a stretch driven at one cruise speed, m."""
    weave_m: float
    """Largest sideways offset of the slow weave about the centre line, m."""
    weave_period_m: tuple[float, float]
    """Range of the weave's wavelength along the lane, m."""
    max_accel: float
    stop_probability: float
    """Chance of a stop before each stretch after the first."""
    stop_duration: tuple[float, float]
    sway: Sway


def turn_shape(radius: float, step: float = 0.01) -> tuple[np.ndarray, float]:
    """A left 90° turn in a frame where the intersection is the origin.

    The curvature rises as a smoothstep to ``1/radius``, holds, and falls
    back, so the heading turns by π/2.  Returns the curve sampled every
    ``step`` metres of arc, from ``(−D, 0)`` heading +x to ``(0, D)`` heading
    +y, and ``D`` (the distance from the intersection at which turning starts).
    """
    total = 0.5 * math.pi * radius
    ramp, hold = 0.6 * total, 0.4 * total
    length = 2.0 * ramp + hold
    u = np.linspace(0.0, length, math.ceil(length / step) + 1)
    x = np.clip(np.minimum(u, length - u) / ramp, 0.0, 1.0)
    kappa = x**3 * (10.0 - 15.0 * x + 6.0 * x * x) / radius
    heading = cumulative_trapezoid(kappa, u, initial=0.0)
    heading *= 0.5 * math.pi / heading[-1]
    xy = np.column_stack(
        [
            cumulative_trapezoid(np.cos(heading), u, initial=0.0),
            cumulative_trapezoid(np.sin(heading), u, initial=0.0),
        ]
    )
    D = float(xy[-1, 0])
    xy[:, 0] -= D
    return xy, D


@dataclass(frozen=True)
class _Piece:
    points: np.ndarray
    """(M, 2) samples from start to end."""
    vmax: float
    stop_before_s: float
    """Stand-still before the piece starts (0 = none)."""


def _line(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    n = max(2, math.ceil(float(np.linalg.norm(b - a)) / SAMPLE_SPACING) + 1)
    return a + np.linspace(0.0, 1.0, n)[:, None] * (b - a)


def _resample(curve: np.ndarray) -> np.ndarray:
    seg = np.linalg.norm(np.diff(curve, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    n = max(2, math.ceil(float(arc[-1]) / SAMPLE_SPACING) + 1)
    keep = np.searchsorted(arc, np.linspace(0.0, arc[-1], n))
    keep[-1] = curve.shape[0] - 1
    return curve[np.unique(keep)]


def _random_walk(
    net: RoadNetwork, rng: np.random.Generator, min_time_s: float, start_still_s: float
) -> list[_Piece]:
    """Pieces (streets, intersections, turns) of a random drive lasting at least ``min_time_s``.

    The drive's duration is bounded from below by driving every piece at its
    speed limit and adding the stops, so the walk stops as soon as that bound
    passes ``min_time_s``: the route is no longer than the session needs.
    """
    nodes_x, nodes_y = np.asarray(net.lines_x), np.asarray(net.lines_y)
    shape, D = turn_shape(net.turn_radius)
    local_turn = _resample(shape)
    grid = (len(nodes_x), len(nodes_y))

    def node(ij: tuple[int, int]) -> np.ndarray:
        return np.array([nodes_x[ij[0]], nodes_y[ij[1]]])

    def inside(ij: tuple[int, int]) -> bool:
        return 0 <= ij[0] < grid[0] and 0 <= ij[1] < grid[1]

    heading = int(rng.integers(4))
    while True:
        ij = (int(rng.integers(grid[0])), int(rng.integers(grid[1])))
        nxt = (ij[0] + int(_DIRECTIONS[heading, 0]), ij[1] + int(_DIRECTIONS[heading, 1]))
        if inside(nxt):
            break
        heading = (heading + 1) % 4
    position = 0.5 * (node(ij) + node(nxt))
    ij = nxt
    pieces: list[_Piece] = []
    time_bound, first = 0.0, True
    while time_bound < min_time_s:
        centre, d_in = node(ij), _DIRECTIONS[heading]
        entry = centre - D * d_in
        cruise = float(rng.uniform(*net.cruise_speed))
        still = start_still_s if first else 0.0
        pieces.append(_Piece(_line(position, entry), cruise, still))
        first = False
        options = [
            (turn, weight)
            for turn, weight in ((0, 0.4), (1, 0.3), (-1, 0.3))
            if inside(
                (
                    ij[0] + int(_DIRECTIONS[(heading + turn) % 4, 0]),
                    ij[1] + int(_DIRECTIONS[(heading + turn) % 4, 1]),
                )
            )
        ]
        weights = np.array([w for _, w in options])
        turn = options[int(rng.choice(len(options), p=weights / weights.sum()))][0]
        stop = (
            float(rng.uniform(*net.stop_duration)) if rng.uniform() < net.stop_probability else 0.0
        )
        if turn == 0:
            exit_point = centre + D * d_in
            pieces.append(_Piece(_line(entry, exit_point), net.through_speed, stop))
        else:
            local = local_turn if turn == 1 else local_turn * np.array([1.0, -1.0])
            c, s = d_in
            R = np.array([[c, -s], [s, c]])
            pts = centre + local @ R.T
            exit_point = pts[-1]
            pieces.append(_Piece(pts, net.turn_speed, stop))
        heading = (heading + turn) % 4
        ij = (ij[0] + int(_DIRECTIONS[heading, 0]), ij[1] + int(_DIRECTIONS[heading, 1]))
        position = exit_point
        time_bound += sum(
            float(np.linalg.norm(np.diff(p.points, axis=0), axis=1).sum()) / p.vmax
            + p.stop_before_s
            for p in pieces[-2:]
        )
    return pieces


def _lane_pieces(
    lane: Lane, rng: np.random.Generator, min_time_s: float, start_still_s: float
) -> list[_Piece]:
    """Stretches of ``lane`` from its start, each with its own cruise speed, until driving
    them at their speeds lasts ``min_time_s``; the route weaves up to ``weave_m`` either
    side of the centre line (a sinusoid of random wavelength, from the centre line)."""
    centre = lane.centre
    seg = np.linalg.norm(np.diff(centre, axis=0), axis=1)
    arc = np.concatenate([[0.0], np.cumsum(seg)])
    tangent = np.gradient(centre, arc, axis=0)
    normal = np.column_stack([-tangent[:, 1], tangent[:, 0]])
    normal /= np.linalg.norm(normal, axis=1, keepdims=True)
    wavelength = float(rng.uniform(*lane.weave_period_m))
    weave = lane.weave_m * np.sin(2.0 * math.pi * arc / wavelength)
    points = centre + weave[:, None] * normal
    pieces: list[_Piece] = []
    start, time_bound = 0, 0.0
    while time_bound < min_time_s:
        if start >= arc.size - 1:
            raise ValueError(f"the lane ({arc[-1]:.0f} m) is too short for the drive")
        end = int(np.searchsorted(arc, arc[start] + rng.uniform(*lane.stretch_m)))
        end = min(end, arc.size - 1)
        cruise = float(rng.uniform(*lane.cruise_speed))
        stop = 0.0
        if not pieces:
            stop = start_still_s
        elif rng.uniform() < lane.stop_probability:
            stop = float(rng.uniform(*lane.stop_duration))
        pieces.append(_Piece(points[start : end + 1], cruise, stop))
        time_bound += float(arc[end] - arc[start]) / cruise + stop
        start = end
    return pieces


def _transition(v0: float, v1: float, a_max: float) -> tuple[float, float]:
    """Duration and distance of a smoothstep speed change from ``v0`` to ``v1``."""
    if v0 == v1:
        return 0.0, 0.0
    T = max(PEAK_SLOPE * abs(v1 - v0) / a_max, MIN_TRANSITION_S)
    return T, 0.5 * T * (v0 + v1)


def _reachable(v0: float, vmax: float, length: float, a_max: float) -> float:
    """Highest speed (≤ vmax) reachable from ``v0`` within ``length`` (either direction)."""
    if _transition(v0, vmax, a_max)[1] <= length:
        return vmax
    lo, hi = v0, vmax
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if _transition(v0, mid, a_max)[1] <= length else (lo, mid)
    return lo


def _cruise_speed(vs: float, ve: float, vmax: float, length: float, a_max: float) -> float:
    """Highest cruise speed for which speeding up from vs and down to ve fit in ``length``."""

    def fits(v: float) -> bool:
        return _transition(vs, v, a_max)[1] + _transition(v, ve, a_max)[1] <= length

    lo = max(vs, ve)
    if fits(vmax):
        return vmax
    hi = vmax
    for _ in range(60):
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if fits(mid) else (lo, mid)
    return lo


def _speed_plan(
    lengths: np.ndarray, pieces: list[_Piece], a_max: float, moving_start: bool
) -> SpeedProfile:
    """Speed phases of the drive; it starts at rest, or at the first street's cruise speed."""
    n = len(pieces)
    vmax = np.array([p.vmax for p in pieces])
    bound = np.empty(n + 1)
    bound[0], bound[n] = (vmax[0] if moving_start else 0.0), 0.0
    bound[1:n] = np.minimum(vmax[:-1], vmax[1:])
    for k in range(n):
        if pieces[k].stop_before_s > 0.0:
            bound[k] = 0.0
    for k in range(n):
        bound[k + 1] = min(bound[k + 1], _reachable(bound[k], vmax[k], lengths[k], a_max))
    for k in range(n - 1, -1, -1):
        bound[k] = min(bound[k], _reachable(bound[k + 1], vmax[k], lengths[k], a_max))
    phases: list[tuple[float, float, float]] = []
    for k, piece in enumerate(pieces):
        if piece.stop_before_s > 0.0:
            phases.append((piece.stop_before_s, 0.0, 0.0))
        vs, ve = bound[k], bound[k + 1]
        vc = _cruise_speed(vs, ve, vmax[k], lengths[k], a_max)
        T1, d1 = _transition(vs, vc, a_max)
        T2, d2 = _transition(vc, ve, a_max)
        if T1 > 0.0:
            phases.append((T1, vs, vc))
        cruise = lengths[k] - d1 - d2
        if cruise > 1e-9 and vc > 0.0:
            phases.append((cruise / vc, vc, vc))
        if T2 > 0.0:
            phases.append((T2, vc, ve))
    table = np.array(phases)
    durations, v0, v1 = table[:, 0], table[:, 1], table[:, 2]
    t0 = np.concatenate([[0.0], np.cumsum(durations)[:-1]])
    s0 = np.concatenate([[0.0], np.cumsum(0.5 * durations * (v0 + v1))[:-1]])
    return SpeedProfile(t0=t0, duration=durations, v0=v0, v1=v1, s0=s0)


def fit_path(s: np.ndarray, xy: np.ndarray, window: int = 2000, overlap: int = 200) -> PlanarPath:
    """Quintic interpolating splines through route samples, ``window`` samples each.

    Fitting a long route piecewise keeps memory flat in the route's length;
    each fit extends ``overlap`` samples (100 m) beyond its window on both
    sides, where an interpolating spline's end effects have decayed below
    machine precision, so consecutive pieces agree where they meet.
    """
    n = s.shape[0]
    splines, starts = [], []
    for a in range(0, max(n - 1, 1), window):
        lo, hi = max(0, a - overlap), min(n, a + window + overlap + 1)
        splines.append(make_interp_spline(s[lo:hi], xy[lo:hi], k=5))
        starts.append(s[a])
    return PlanarPath(splines=tuple(splines), starts=np.array(starts), length=float(s[-1]))


def plan_drive(
    net: RoadNetwork | Lane,
    duration_s: float,
    rng: np.random.Generator,
    moving_start: bool = False,
) -> VehicleTrajectory:
    """A random drive through ``net`` (a grid, or one lane) lasting at least ``duration_s``.

    The route is made long enough that even at every piece's speed limit the
    drive lasts longer than asked; the caller simulates only ``duration_s``.
    ``moving_start``: no standing phase, the first sample already at the first street's
    cruise speed (with the sway that speed brings), as a recording started while driving.
    """
    still = 0.0 if moving_start else START_STILL_S
    if isinstance(net, Lane):
        pieces = _lane_pieces(net, rng, duration_s + 30.0, still)
    else:
        pieces = _random_walk(net, rng, duration_s + 30.0, still)
    points = [pieces[0].points] + [p.points[1:] for p in pieces[1:]]
    xy = np.concatenate(points)
    s = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(xy, axis=0), axis=1))])
    bounds = np.cumsum([0] + [p.points.shape[0] - 1 for p in pieces])
    lengths = np.diff(s[bounds])
    path = fit_path(s, xy)
    speed = _speed_plan(lengths, pieces, net.max_accel, moving_start)
    speed = SpeedProfile(
        t0=speed.t0,
        duration=speed.duration,
        v0=speed.v0,
        v1=speed.v1,
        s0=np.minimum(speed.s0, path.length),
    )
    return VehicleTrajectory(path=path, speed=speed, sway=net.sway)


def random_sway(
    rng: np.random.Generator, body_height: float, reference_speed: float, scale: float = 1.0
) -> Sway:
    """Suspension motion of a car: roll 0.008 rad per m/s² of lateral acceleration, pitch
    0.006 rad per m/s² of braking, and road vibration of up to 0.4° roll and pitch and 7 mm
    heave at ``reference_speed`` (random frequencies 0.7–5 Hz), all times ``scale``."""
    k = 3
    amplitudes = np.array([[0.004, 0.002, 0.001], [0.004, 0.002, 0.001], [0.004, 0.002, 0.001]])
    freqs = 2.0 * math.pi * rng.uniform([0.7, 1.5, 3.0], [1.2, 2.5, 5.0], size=(3, k))
    return Sway(
        body_height=body_height,
        roll_per_lateral_accel=0.008 * scale,
        pitch_per_longitudinal_accel=0.006 * scale,
        reference_speed=reference_speed,
        amplitudes=amplitudes * scale,
        angular_frequencies=freqs,
        phases=rng.uniform(0.0, 2.0 * math.pi, size=(3, k)),
    )

"""Chessboard sessions of a mobile-robot rig, in the geometry alone: the cases that break it.

The way most people with a mobile robot calibrate: a small board (0.5 × 0.3 m)
standing on the floor 0.5–1.5 m away, a 360° laser, a room around it.  Each
view gives the board's inner corners in undistorted pixels (projected with
pixel noise, no image: corner detection is tested on real images) and the
laser's scans (2D ray casting of the laser plane against the board, the room's
walls and a box, with range noise and an optional range scale).  Options make
the cases that the estimator must survive:

* ``motion``: ``full`` (board tilted and turned), ``yaw_only`` (every board
  upright and turned about the vertical: the laser's height and tilt become
  unobservable) or ``yaw_only_near`` (the same, all at one distance: a range
  scale and a shift along the line of sight look alike);
* ``laser_fov_deg``: 360 (a robot's LDS) down to a front-facing scanner;
* ``mismatched``: views whose scan shows another board pose than the image
  (the image repeats the previous view's pose, as in the real tb3 recording);
* ``distractors``: flat things beside the board — a wall behind, a box with a
  board-wide face nearer than the board;
* ``range_scale``: the laser's ranges are this many times the true ones.

The true ``T_CL`` is a level laser behind and below the camera, tilted by
``tilt_deg`` (within the estimator's level-laser prior).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Literal

import numpy as np
from hybridnav.datasets.geometry import make_T, so3_exp, transform_points
from hybridnav.datasets.simulate.stand_poses import rotation
from hybridnav.datasets.stands import CheckerboardStand
from pydantic import BaseModel, ConfigDict, Field

Motion = Literal["full", "yaw_only", "yaw_only_near"]
K_RIG = np.array([[500.0, 0.0, 320.0], [0.0, 500.0, 240.0], [0.0, 0.0, 1.0]])
RESOLUTION = (640, 480)
BOARD = CheckerboardStand(inner_corners=(11, 8), square=0.019, board_size=(0.5, 0.3))
"""The tb3 recording's board: 11 × 8 inner corners of 19 mm on a 0.50 × 0.30 m panel."""
RANGE_MAX = 8.0


class RigBoardOptions(BaseModel):
    """A simulated mobile-robot chessboard session (see the module docstring)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    views: int = Field(10, ge=2)
    motion: Motion = "yaw_only"
    laser_fov_deg: float = Field(360.0, gt=10.0, le=360.0)
    beams: int = Field(720, ge=36)
    """Beams over the field of view."""
    scans_per_view: int = Field(3, ge=1)
    range_sigma: float = Field(0.005, ge=0.0)
    range_scale: float = Field(1.0, gt=0.5, lt=1.5)
    pixel_sigma: float = Field(0.2, ge=0.0)
    mismatched: int = Field(0, ge=0)
    distractors: bool = True
    tilt_deg: float = Field(0.5, ge=0.0)
    """Roll and pitch of the true laser against level (deg)."""
    min_distance: float = Field(0.5, gt=0.2)
    max_distance: float = Field(1.5, gt=0.3)
    seed: int = Field(0, ge=0)


@dataclass(frozen=True)
class RigView:
    """One view: what the camera and the laser report, and what was true."""

    T_C_O: np.ndarray
    """The board pose the image shows."""
    corners_px: np.ndarray
    """(N, 2) undistorted pixels of ``BOARD.corners_O()``, with noise."""
    scans: np.ndarray
    """(scans_per_view, beams) ranges (NaN: no return)."""
    mismatched: bool
    """The scans show another board pose than the image."""
    board_beams: np.ndarray
    """Beam indices that hit the board in the scans (the truth of the segment choice)."""


@dataclass(frozen=True)
class RigSession:
    options: RigBoardOptions
    T_C_L: np.ndarray
    """True laser → camera."""
    angles: np.ndarray
    """(beams,) beam angles (rad)."""
    angle_increment: float
    views: tuple[RigView, ...]
    stand: CheckerboardStand = BOARD

    @property
    def K(self) -> np.ndarray:
        return K_RIG


def true_T_C_L(tilt_deg: float) -> np.ndarray:
    """A level laser (x ahead, z up) 130 mm behind, 10 mm left of and 50 mm below the camera,
    yawed 2°, tilted by ``tilt_deg`` in roll and pitch."""
    R_level = np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])
    tilt = math.radians(tilt_deg)
    R = R_level @ so3_exp(np.array([tilt, -tilt, math.radians(2.0)]))
    return make_T(R, np.array([-0.01, 0.05, -0.13]))


def _board_pose(opt: RigBoardOptions, T_C_L: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A board pose whose corners are all in the image and which the laser plane crosses."""
    n_L, q = T_C_L[:3, 2], T_C_L[:3, 3]
    near = opt.motion == "yaw_only_near"
    for _ in range(10000):
        yaw = math.radians(rng.uniform(-40.0, 40.0))
        pitch = math.radians(rng.uniform(-25.0, 25.0)) if opt.motion == "full" else 0.0
        roll = math.radians(rng.uniform(-20.0, 20.0)) if opt.motion == "full" else 0.0
        R = rotation(yaw, pitch, roll)
        z = (
            rng.uniform(0.95, 1.05) * 0.5 * (opt.min_distance + opt.max_distance)
            if near
            else rng.uniform(opt.min_distance, opt.max_distance)
        )
        x = rng.uniform(-0.25, 0.25) * z
        # the board's centre at a height that puts the laser line across it
        offset = rng.uniform(-0.3, 0.3) * BOARD.board_size[1]
        y = (offset + n_L @ q - n_L[0] * x - n_L[2] * z) / n_L[1]
        T = make_T(R, np.array([x, y, z]))
        px = _project(T, BOARD.corners_O())
        if np.all((px > 5) & (px < np.array(RESOLUTION) - 5)) and _board_cut(T, T_C_L) is not None:
            return T
    raise RuntimeError("no board pose found")


def _project(T_C_X: np.ndarray, p: np.ndarray) -> np.ndarray:
    c = transform_points(T_C_X, p)
    return c[:, :2] / c[:, 2:3] @ K_RIG[:2, :2].T + K_RIG[:2, 2]


def _board_cut(T_C_O: np.ndarray, T_C_L: np.ndarray) -> np.ndarray | None:
    """(2, 2) the board's cut by the laser plane, as a segment in the scan plane."""
    T_L_O = np.linalg.inv(T_C_L) @ T_C_O
    w, h = BOARD.board_size[0] / 2.0, BOARD.board_size[1] / 2.0
    corners = transform_points(T_L_O, np.array([[0, -w, -h], [0, w, -h], [0, w, h], [0, -w, h]]))
    pts = []
    for a, b in zip(corners, np.roll(corners, -1, axis=0), strict=True):
        if (a[2] > 0) != (b[2] > 0):
            s = a[2] / (a[2] - b[2])
            pts.append((a + s * (b - a))[:2])
    return np.array(pts) if len(pts) == 2 else None


def _distractors(opt: RigBoardOptions, board: np.ndarray, rng: np.random.Generator) -> list:
    """Flat things in the scan plane: the room's walls and, with ``distractors``, a wall
    nearer behind the board's side and a box with a board-wide face nearer than the board."""
    segs = []
    half = (rng.uniform(2.5, 3.5), rng.uniform(2.0, 3.0))
    room = np.array(
        [[-half[0], -half[1]], [half[0], -half[1]], [half[0], half[1]], [-half[0], half[1]]]
    )
    segs += [(a, b) for a, b in zip(room, np.roll(room, -1, axis=0), strict=True)]
    if not opt.distractors:
        return segs
    r_board = float(np.linalg.norm(board.mean(axis=0)))
    ends = np.arctan2(board[:, 1], board[:, 0])
    lo, hi = float(ends.min()), float(ends.max())  # the board's bearings (it faces the laser)
    side = rng.choice([-1.0, 1.0])
    # a box nearer than the board, beside it (5–60° clear of it), a face as wide as the board
    r_box = rng.uniform(0.6, 0.9) * r_board
    width = rng.uniform(0.45, 0.55)
    half = math.atan2(0.5 * width, r_box) + 0.35  # its face's and side's angular half-width
    gap = math.radians(rng.uniform(5.0, 60.0)) + half
    b_bearing = hi + gap if side > 0 else lo - gap
    c = r_box * np.array([math.cos(b_bearing), math.sin(b_bearing)])
    u = np.array([-math.sin(b_bearing), math.cos(b_bearing)])
    v = np.array([math.cos(b_bearing), math.sin(b_bearing)])
    quad = [c - 0.5 * width * u, c + 0.5 * width * u, c + 0.5 * width * u + 0.3 * v]
    quad.append(c - 0.5 * width * u + 0.3 * v)
    segs += [(quad[k], quad[(k + 1) % 4]) for k in range(4)]
    # a 1.2 m stretch of wall on the other side, at about the board's distance, clear of it
    r_wall = rng.uniform(1.0, 1.3) * r_board
    w_half = math.atan2(0.6, r_wall) + 0.3  # its angular half-width, turned, with margin
    w_bearing = (lo - w_half if side > 0 else hi + w_half) - side * math.radians(
        rng.uniform(5.0, 30.0)
    )
    wc = r_wall * np.array([math.cos(w_bearing), math.sin(w_bearing)])
    wd = np.array([-math.sin(w_bearing), math.cos(w_bearing)])
    wd = math.cos(0.5) * wd + math.sin(0.5) * np.array([math.cos(w_bearing), math.sin(w_bearing)])
    segs.append((wc - 0.6 * wd, wc + 0.6 * wd))
    return segs


def _cast(angles: np.ndarray, segs: list) -> tuple[np.ndarray, np.ndarray]:
    """Range of each beam to the nearest segment, and which segment (index) it hit."""
    d = np.column_stack([np.cos(angles), np.sin(angles)])
    best = np.full(len(angles), np.inf)
    which = np.full(len(angles), -1)
    for k, (a, b) in enumerate(segs):
        e = b - a
        den = d[:, 0] * (-e[1]) - d[:, 1] * (-e[0])
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (a[0] * (-e[1]) - a[1] * (-e[0])) / den
            s = (d[:, 0] * a[1] - d[:, 1] * a[0]) / den
        hit = np.isfinite(t) & (t > 0.05) & (s >= 0.0) & (s <= 1.0) & (t < best)
        best[hit], which[hit] = t[hit], k
    return best, which


def simulate_rig_board(opt: RigBoardOptions) -> RigSession:
    """A session of ``opt.views`` views (see the module docstring)."""
    rng = np.random.default_rng([opt.seed, 27])
    T_C_L = true_T_C_L(opt.tilt_deg)
    fov = math.radians(opt.laser_fov_deg)
    inc = fov / opt.beams
    angles = (
        -fov / 2.0 + inc * np.arange(opt.beams)
        if opt.laser_fov_deg < 360
        else (-math.pi + inc * np.arange(opt.beams))
    )
    poses = [_board_pose(opt, T_C_L, rng) for _ in range(opt.views)]
    bad = set(rng.choice(np.arange(1, opt.views), size=min(opt.mismatched, opt.views - 1),
                         replace=False).tolist())  # fmt: skip
    views = []
    for i, T in enumerate(poses):
        shown = poses[i - 1] if i in bad else T  # the image repeats the previous pose
        cut = _board_cut(T, T_C_L)
        assert cut is not None
        segs = [(cut[0], cut[1]), *_distractors(opt, cut, rng)]
        r, which = _cast(angles, segs)
        r = np.where(r < RANGE_MAX, r, np.nan)
        scans = opt.range_scale * r[None, :] + opt.range_sigma * rng.standard_normal(
            (opt.scans_per_view, len(angles))
        )
        px = _project(shown, BOARD.corners_O()) + opt.pixel_sigma * rng.standard_normal(
            (len(BOARD.corners_O()), 2)
        )
        views.append(RigView(shown, px, scans, i in bad, np.flatnonzero(which == 0)))
    return RigSession(opt, T_C_L, angles, inc, tuple(views))

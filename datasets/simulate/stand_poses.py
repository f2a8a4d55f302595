"""Random stand poses for calibration views: valid ones, and ones that break the rule on purpose.

A pose ``T_C_O`` is drawn as: the stand's distance, the image column of its
centre, yaw/pitch/roll about its own axes (z_O down, y_O right, x_O its
normal), and the signed offset of its centre from the true laser plane, which
fixes the centre's height so that the scan line crosses the square where
wanted.  Candidates are drawn until the view is of the kind asked for:

* ``valid``: every ring wholly in the image with a margin, the laser cutting
  p2, p3, p4 at least ``edge_margin_m`` from the ends of their edges;
* ``ring_out`` (``corners_out`` for a chessboard): the laser as for a valid
  view, but some ring centres (corners) project outside the image and the
  others inside (the stand is partly seen, not simply absent);
* ``laser_above`` / ``laser_below``: rings in the image, the scan line passing
  clear of the square, above or below it (no p2, p3, p4 at all);
* ``laser_partial``: rings in the image, the stand rolled so steeply that the
  line leaves the square through its top or bottom edge: some of p2…p4 are
  cut and at least one is clearly missed.

Invalid kinds are drawn with a clear violation (a ring centre out, a line
missing an edge by more than ``edge_margin_m``) so that the rule's verdict does
not hang on a pixel.  Every pose keeps the stand between the camera and the
background (``clutter.MIN_DEPTH_M``) and inside the room.
"""

from __future__ import annotations

import itertools
import math
from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from hybridnav.datasets.errors import ConfigError
from hybridnav.datasets.geometry import invert_T, make_T, transform_points
from hybridnav.datasets.sensors import CameraConfig, LaserConfig
from hybridnav.datasets.simulate.clutter import CEILING_Y, FLOOR_Y, MIN_DEPTH_M
from hybridnav.datasets.simulate.stand_scene import stand_surfaces_O
from hybridnav.datasets.simulate.stand_truth import Cut, edges_O, evaluate_view, points_in_image
from hybridnav.datasets.stands import CheckerboardStand, Morozov2024Stand, RingStand

R_C_O_FACING = np.array([[0.0, 1.0, 0.0], [0.0, 0.0, 1.0], [1.0, 0.0, 0.0]])
"""Stand facing the camera upright: x_O = z_C (away), y_O = x_C (right), z_O = y_C (down)."""

RING_INVALID_KINDS = ("ring_out", "laser_above", "laser_below", "laser_partial")
BOARD_INVALID_KINDS = ("corners_out", "laser_above", "laser_below")


@dataclass(frozen=True)
class PoseLimits:
    """Ranges the poses are drawn from (degrees, metres, pixels)."""

    min_distance: float = 1.2
    max_distance: float = 3.0
    yaw_deg: float = 40.0
    pitch_deg: float = 30.0
    roll_deg: float = 20.0
    partial_roll_deg: tuple[float, float] = (35.0, 65.0)
    ring_margin_px: float = 8.0
    edge_margin_m: float = 0.03
    min_segment_m: float = 0.08
    max_attempts: int = 20000


def invalid_kinds(stand: RingStand | CheckerboardStand) -> tuple[str, ...]:
    """The ways a view of this stand is made invalid on purpose."""
    return BOARD_INVALID_KINDS if isinstance(stand, CheckerboardStand) else RING_INVALID_KINDS


def assign_kinds(
    n_views: int,
    invalid_fraction: float,
    stand: RingStand | CheckerboardStand,
    rng: np.random.Generator,
) -> list[str]:
    """``round(fraction · n)`` views made invalid, at random places, cycling over the kinds."""
    n_invalid = round(invalid_fraction * n_views)
    kinds = ["valid"] * n_views
    order = list(rng.permutation(invalid_kinds(stand)))
    for j, i in enumerate(sorted(rng.choice(n_views, size=n_invalid, replace=False).tolist())):
        kinds[i] = str(order[j % len(order)])
    return kinds


def rotation(yaw: float, pitch: float, roll: float) -> np.ndarray:
    """``R_C_O`` of a stand turned by yaw (about z_O), pitch (about y_O), roll (about x_O)."""
    cy, sy, cp, sp, cr, sr = (f(a) for a in (yaw, pitch, roll) for f in (math.cos, math.sin))
    Rz = np.array([[cy, -sy, 0.0], [sy, cy, 0.0], [0.0, 0.0, 1.0]])
    Ry = np.array([[cp, 0.0, sp], [0.0, 1.0, 0.0], [-sp, 0.0, cp]])
    Rx = np.array([[1.0, 0.0, 0.0], [0.0, cr, -sr], [0.0, sr, cr]])
    return R_C_O_FACING @ Rz @ Ry @ Rx


def stand_extent_O(stand: RingStand | CheckerboardStand) -> np.ndarray:
    """Every vertex of the stand's surfaces in O, for the room-fit check."""
    return np.vstack([s.vertices for s in stand_surfaces_O(stand)])


def physical_edges_O(
    stand: RingStand | CheckerboardStand,
) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """The feature edges as far as material goes: the back plate's right leg runs √2·m past
    the level of D, where the laser would still see an edge that is not the rule's p4."""
    edges = edges_O(stand)
    if isinstance(stand, Morozov2024Stand):
        a, b = edges["p4"]
        edges["p4"] = (a, b - np.array([0.0, 0.0, math.sqrt(2.0) * stand.m]))
    return edges


def _clear_misses(
    stand: RingStand | CheckerboardStand, T_O_L: np.ndarray, margin_m: float
) -> dict[str, bool]:
    """Which feature edges the laser plane misses by more than ``margin_m`` along the edge."""
    n, q = T_O_L[:3, 2], T_O_L[:3, 3]
    out: dict[str, bool] = {}
    for name, (a, b) in physical_edges_O(stand).items():
        denom = float(n @ (b - a))
        if abs(denom) < 1e-12:
            out[name] = True
            continue
        s, slack = float(n @ (q - a)) / denom, margin_m / float(np.linalg.norm(b - a))
        out[name] = s < -slack or s > 1.0 + slack
    return out


class _Sampler:
    """Draws candidate poses and tells which kind of view each gives (geometry only)."""

    def __init__(
        self,
        stand: RingStand | CheckerboardStand,
        camera: CameraConfig,
        laser: LaserConfig,
        T_C_L: np.ndarray,
        limits: PoseLimits,
        rng: np.random.Generator,
    ) -> None:
        self.stand, self.camera, self.laser, self.T_C_L = stand, camera, laser, T_C_L
        self.limits, self.rng = limits, rng
        self.extent_O = stand_extent_O(stand)
        self.size = stand.b if isinstance(stand, RingStand) else stand.board_size[1]
        self.n_C, self.q_C = T_C_L[:3, 2], T_C_L[:3, 3]

    def candidate(self, kind: str) -> np.ndarray | None:
        lim, rng, cam = self.limits, self.rng, self.camera
        roll_max = lim.roll_deg
        if kind == "laser_partial":
            roll = math.radians(rng.uniform(*lim.partial_roll_deg)) * rng.choice([-1.0, 1.0])
        else:
            roll = math.radians(rng.uniform(-roll_max, roll_max))
        R = rotation(
            math.radians(rng.uniform(-lim.yaw_deg, lim.yaw_deg)),
            math.radians(rng.uniform(-lim.pitch_deg, lim.pitch_deg)),
            roll,
        )
        if kind in ("laser_above", "laser_below"):
            delta = rng.uniform(0.45, 0.9) * self.size * rng.choice([-1.0, 1.0])
        else:
            delta = rng.uniform(-0.3, 0.3) * self.size
        w = cam.resolution[0]
        out = kind in ("ring_out", "corners_out")
        u = rng.uniform(-0.15 * w, 1.15 * w) if out else rng.uniform(0.3 * w, 0.7 * w)
        z = rng.uniform(lim.min_distance, lim.max_distance)
        fx, _, cx, _ = cam.intrinsics
        x = (u - cx) / fx * z
        n, q = self.n_C, self.q_C
        if abs(n[1]) < 0.2:
            return None
        y = (delta + n @ q - n[0] * x - n[2] * z) / n[1]
        t = np.array([x, y, z])
        if not lim.min_distance <= np.linalg.norm(t) <= lim.max_distance:
            return None
        T = make_T(R, t)
        pts = transform_points(T, self.extent_O)
        in_room = (pts[:, 2] > 0.3) & (pts[:, 2] < MIN_DEPTH_M - 0.2)
        in_room &= (pts[:, 1] > CEILING_Y + 0.2) & (pts[:, 1] < FLOOR_Y - 0.2)
        return T if bool(np.all(in_room)) else None

    def is_kind(self, T_C_O: np.ndarray, kind: str) -> bool:
        lim = self.limits
        truth = evaluate_view(
            self.stand, self.camera, self.laser, T_C_O, self.T_C_L, margin_px=lim.ring_margin_px
        )
        targets_ok = all(truth.targets_in_image)
        cuts = truth.cuts
        cuts_ok = all(c is not None and c.margin() >= lim.edge_margin_m for c in cuts.values())
        if kind == "valid":
            return targets_ok and cuts_ok and self._segments_ok(cuts)
        if kind in ("ring_out", "corners_out"):
            inside = self._centres_in_image(T_C_O)
            return cuts_ok and 0 < sum(inside) < len(inside)
        if not targets_ok:
            return False
        T_O_L = invert_T(T_C_O) @ self.T_C_L
        clear_miss = _clear_misses(self.stand, T_O_L, lim.edge_margin_m)
        if kind in ("laser_above", "laser_below"):
            return all(clear_miss.values()) and self._misses_square(T_O_L) == kind
        present = [c for c in cuts.values() if c is not None]
        return (
            any(clear_miss.values())
            and bool(present)
            and all(c.margin() >= lim.edge_margin_m for c in present)
        )

    def _segments_ok(self, cuts: dict[str, Cut | None]) -> bool:
        pts = [c.p_O for c in cuts.values()]
        return all(
            np.linalg.norm(a - b) >= self.limits.min_segment_m for a, b in itertools.pairwise(pts)
        )

    def _centres_in_image(self, T_C_O: np.ndarray) -> list[bool]:
        """Which ring centres (chessboard corners) project inside the image."""
        if isinstance(self.stand, CheckerboardStand):
            centres = self.stand.corners_O()
        else:
            centres = self.stand.ring_centres_O()
        return [points_in_image(self.camera, transform_points(T_C_O, c), 0.0) for c in centres]

    def _misses_square(self, T_O_L: np.ndarray) -> str | None:
        """``laser_above``/``laser_below`` when the plane passes clear of the square (or board)."""
        n, q = T_O_L[:3, 2], T_O_L[:3, 3]
        if isinstance(self.stand, CheckerboardStand):
            hw, hh = self.stand.board_size[0] / 2.0, self.stand.board_size[1] / 2.0
        else:
            hw = hh = self.stand.b / 2.0
        corners = np.array([[0.0, sy * hw, sz * hh] for sy in (-1, 1) for sz in (-1, 1)])
        side = (corners - q) @ n
        if np.any(np.abs(side) < self.limits.edge_margin_m) or len(set(np.sign(side))) > 1:
            return None
        if abs(n[2]) < 1e-9:
            return None
        z_cross = float(n @ q) / n[2]  # where the plane crosses the O z axis (y = 0, x = 0)
        return "laser_above" if z_cross < 0.0 else "laser_below"


def sample_pose(
    kind: str,
    stand: RingStand | CheckerboardStand,
    camera: CameraConfig,
    laser: LaserConfig,
    T_C_L: np.ndarray,
    rng: np.random.Generator,
    limits: PoseLimits = PoseLimits(),
    accept: Callable[[np.ndarray], bool] | None = None,
) -> np.ndarray:
    """A stand pose ``T_C_O`` giving a view of ``kind`` (see the module docstring).

    Args:
        accept: a final check of a geometrically acceptable pose (the caller's
            line-of-sight test in the full scene); ``None`` accepts it.

    Raises:
        ConfigError: no such pose found (the stand does not fit the camera well).
    """
    sampler = _Sampler(stand, camera, laser, T_C_L, limits, rng)
    for _ in range(limits.max_attempts):
        T = sampler.candidate(kind)
        if T is not None and sampler.is_kind(T, kind) and (accept is None or accept(T)):
            return T
    raise ConfigError(
        "--stand",
        f"no '{kind}' view of this stand found in {limits.max_attempts} random poses at "
        f"{limits.min_distance}-{limits.max_distance} m (stand too large or too small?)",
    )

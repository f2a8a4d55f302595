"""The ground under the body, seen by a vertical 2D laser, as factors on plane landmarks.

The horizontal laser's scan matching sees x, y and yaw; the camera and the IMU
are left with the height, and on the demo's 300 m drive the height drifted
0.6 m while x and y stayed within 0.3 m.  A laser whose scan plane contains the
vertical sees the road (or the floor) below the body as a line.  The line is
fitted in the laser plane to the beams pointing down — OpenCV's ``fitLine``
with a Huber loss, then least squares on the points within a few range sigmas
of it — and enters the graph on a plane landmark ``π = (n, d)`` (GTSAM's
``OrientedPlane3``, points with ``n·x + d = 0``), as two residuals:

    e₁ = n · (T_W_B c_B) + d      the inliers' centroid lies on the plane (height)
    e₂ = n · (R_W_B u_B)          the line's direction lies in it (tilt across the scan)

with the least-squares sigmas of a line's offset and slope, ``σ/√N`` and
``σ/(√N·s)`` (σ the fit's residual RMS, N inliers, s their RMS spread along the
line), which are uncorrelated at the centroid; both are floored because the
ground is not a mathematical plane.  One line says nothing about the slope
along the direction of travel; the keyframes sharing a plane do, and a prior on
the plane's normal (around the vertical, loose: real roads slope) keeps a plane
seen by one keyframe well posed.  The pose Jacobian comes from GTSAM's own
``Pose3.transformFrom`` and ``Rot3.rotate``; the plane Jacobian follows
``OrientedPlane3.retract`` (the normal moves along ``Unit3.basis``, the distance
adds); both are tested against numerical derivatives.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import cv2
import gtsam
import numpy as np
from gtsam.symbol_shorthand import G, X
from hybridnav.stages.fuse.config import GroundSettings
from hybridnav.stages.fuse.graph import FusionGraph

UP = np.array([0.0, 0.0, 1.0])
"""The world frame's z points up (gravity alignment, or ENU with GNSS)."""


@dataclass(frozen=True)
class GroundLine:
    """A ground line in the body frame and the sigmas of its two residuals."""

    centroid_B: np.ndarray
    direction_B: np.ndarray
    sigma_m: float
    sigma_rad: float
    inliers: int


def _fit(points: np.ndarray, dist: int) -> tuple[np.ndarray, np.ndarray]:
    vx, vy, x0, y0 = cv2.fitLine(points.astype(np.float32), dist, 0, 0.001, 0.001).ravel()
    return np.array([x0, y0], float), np.array([vx, vy], float)


@dataclass(frozen=True)
class Line2D:
    """A line fitted to the inliers of 2D points, with the least-squares sigmas of its
    offset and direction (uncorrelated at the centroid)."""

    centroid: np.ndarray
    direction: np.ndarray
    inliers: int
    span: float
    """Extent of the inliers along the line."""
    sigma_offset: float
    """``σ/√N``, σ the residual RMS across the line."""
    sigma_angle: float
    """``σ/(√N·s)``, s the inliers' RMS spread along the line."""


def robust_line_2d(points: np.ndarray, band: float, min_points: int) -> Line2D | int:
    """OpenCV's ``fitLine`` with a Huber loss, then least squares on the points within
    ``band`` of it; the number of those points instead when fewer than ``min_points``."""
    p0, v = _fit(points, cv2.DIST_HUBER)
    offset = (points - p0) @ np.array([-v[1], v[0]])
    inliers = points[np.abs(offset) < band]
    if len(inliers) < min_points:
        return len(inliers)
    centroid, v = _fit(inliers, cv2.DIST_L2)
    along = (inliers - centroid) @ v
    across = (inliers - centroid) @ np.array([-v[1], v[0]])
    sigma = float(np.sqrt(across @ across / max(len(inliers) - 2, 1)))
    root_n = math.sqrt(len(inliers))
    return Line2D(
        centroid=centroid,
        direction=v,
        inliers=len(inliers),
        span=float(np.ptp(along)),
        sigma_offset=sigma / root_n,
        sigma_angle=sigma / (root_n * float(np.std(along))),
    )


def fit_ground_line(
    points_L: np.ndarray,
    T_B_L: np.ndarray,
    R_W_B: np.ndarray,
    range_sigma: float,
    settings: GroundSettings,
) -> GroundLine | str:
    """The ground line under the body in one (de-skewed) scan, or why there is none.

    Args:
        points_L: the scan's points in the laser frame (z = 0 up to the de-skewing).
        T_B_L: the laser's placement on the body.
        R_W_B: the body's predicted attitude (only what is down matters).
        range_sigma: the laser's range noise, for the inlier band.
    """
    down_B = R_W_B.T @ -UP
    rays = points_L @ T_B_L[:3, :3].T
    cos_down = (rays @ down_B) / np.maximum(np.linalg.norm(rays, axis=1), 1e-9)
    flat = points_L[cos_down > math.cos(math.radians(settings.cone_deg)), :2]
    if len(flat) < settings.min_points:
        return f"fewer than {settings.min_points} beams point at the ground"
    line = robust_line_2d(flat, settings.inlier_sigmas * range_sigma, settings.min_points)
    if isinstance(line, int):
        return f"only {line} ground beams on one line"
    if line.span < settings.min_span_m:
        return f"ground line shorter than {settings.min_span_m:g} m"
    c, v = line.centroid, line.direction
    u_B = T_B_L[:3, :3] @ np.array([v[0], v[1], 0.0])
    tilt = math.degrees(math.asin(min(abs(float(u_B @ down_B)), 1.0)))
    if tilt > settings.max_tilt_deg:
        return f"line tilted {tilt:.0f}° from the horizontal: not ground"
    return GroundLine(
        centroid_B=T_B_L[:3, :3] @ np.array([c[0], c[1], 0.0]) + T_B_L[:3, 3],
        direction_B=u_B,
        sigma_m=max(line.sigma_offset, settings.min_sigma_m),
        sigma_rad=max(line.sigma_angle, settings.min_sigma_rad),
        inliers=line.inliers,
    )


def ground_residual(
    T_W_B: gtsam.Pose3, plane: gtsam.OrientedPlane3, line: GroundLine, jacobians: bool = False
) -> tuple[np.ndarray, np.ndarray | None, np.ndarray | None]:
    """``(e, H_pose, H_plane)`` of one ground line; the Jacobians (2×6, 2×3) only if asked."""
    n, d = plane.normal().point3(), plane.distance()
    H_xp = np.zeros((3, 6), order="F") if jacobians else None
    H_wr = np.zeros((3, 3), order="F") if jacobians else None
    if jacobians:
        x = T_W_B.transformFrom(line.centroid_B, H_xp, np.zeros((3, 3), order="F"))
        w = T_W_B.rotation().rotate(line.direction_B, H_wr, np.zeros((3, 3), order="F"))
    else:
        x = T_W_B.transformFrom(line.centroid_B)
        w = T_W_B.rotation().rotate(line.direction_B)
    e = np.array([n @ x + d, n @ w])
    if not jacobians:
        return e, None, None
    H_pose = np.vstack([n @ H_xp, np.concatenate([n @ H_wr, np.zeros(3)])])
    basis = plane.normal().basis()
    H_plane = np.array([[*(x @ basis), 1.0], [*(w @ basis), 0.0]])
    return e, H_pose, H_plane


def ground_factor(
    pose_key: int, plane_key: int, line: GroundLine, huber_k: float
) -> gtsam.CustomFactor:
    """A robust CustomFactor on (T_W_B, π) for one ground line."""
    noise = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(huber_k),
        gtsam.noiseModel.Diagonal.Sigmas(np.array([line.sigma_m, line.sigma_rad])),
    )

    def error(_: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        e, H_pose, H_plane = ground_residual(
            values.atPose3(pose_key), values.atOrientedPlane3(plane_key), line, H is not None
        )
        if H is not None:
            H[0] = H_pose
            H[1] = H_plane
        return e

    return gtsam.CustomFactor(noise, [pose_key, plane_key], error)


class GroundPlanes:
    """The plane landmarks of a session: a new one after every ``plane_length_m`` of travel."""

    def __init__(self, settings: GroundSettings) -> None:
        self.settings = settings
        self.planes = 0
        self._origin: np.ndarray | None = None

    def observe(
        self, k: int, t_ns: int, pose: gtsam.Pose3, line: GroundLine, graph: FusionGraph
    ) -> None:
        """Put keyframe k's line on the current plane, opening a new plane when due (the
        keyframe at a switch is on both, which ties consecutive planes together)."""
        s = self.settings
        x = pose.transformFrom(line.centroid_B)
        if self._origin is not None:
            graph.touch(G(self.planes - 1), t_ns)
            graph.add("ground", ground_factor(X(k), G(self.planes - 1), line, s.huber_k))
            if np.linalg.norm((x - self._origin)[:2]) < s.plane_length_m:
                return
        j = self.planes
        self.planes += 1
        self._origin = x
        graph.insert(G(j), gtsam.OrientedPlane3(gtsam.Unit3(UP), -float(x[2])), t_ns)
        graph.add(
            "prior",
            gtsam.OrientedPlane3DirectionPrior(
                G(j), np.array([*UP, 0.0]), gtsam.noiseModel.Isotropic.Sigma(2, s.slope_sigma_rad)
            ),
        )
        graph.add("ground", ground_factor(X(k), G(j), line, s.huber_k))

"""The roll of the body from facades: the vertical laser's cut of a wall lies in that wall.

Nothing else in the graph sees the tilt on a straight drive: the IMU trades it against
its accelerometer bias, the scan matches are levelled and the ground plane tilts with
the body.  A vertical laser whose scan plane runs across the body cuts a facade beside
the street in a line; the horizontal laser cuts the same facade in a line along it.
Facades are vertical, so the facade's normal is the horizontal direction perpendicular
to the horizontal line, and the vertical line lies in the facade:

    e = n_W · (R_W_B u_B),   n_W = unit(z × horizontal(R_W_B v_B))

with ``u_B`` the vertical laser's line and ``v_B`` the horizontal laser's, both in the
body frame.  Turning the body about its yaw moves ``u`` and ``n`` together, and a pitch
keeps a line of a wall in it, so ``e`` measures one direction: the rotation about the
facade's own horizontal line, the roll beside a street.  The sigma is the line fit's
(``σ/(√N·s)``) with a floor (``min_sigma_rad``: real walls are vertical to a few mrad).

Measured with the true poses on a simulated urban session (docs/decisions/021-*): 0.47–0.58
mrad per facade and keyframe, −0.11 to −0.14 mrad mean.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import gtsam
import numpy as np
from hybridnav.stages.fuse.config import FacadeSettings
from hybridnav.stages.fuse.ground import UP, robust_line_2d

MAX_LINE_TILT_DEG = 10.0
"""A facade's vertical cut within this of the vertical, its horizontal one of the horizontal
(by the predicted attitude): anything else is not a wall beside the body."""


@dataclass(frozen=True)
class FacadeLine:
    """One facade seen by both lasers at a keyframe, in the body frame."""

    u_B: np.ndarray
    """Unit direction of the vertical laser's line on the facade."""
    v_B: np.ndarray
    """Unit direction of the horizontal laser's line on the same facade."""
    sigma_rad: float


def _vertical_lines(
    points_G: np.ndarray, T_B_G: np.ndarray, up_B: np.ndarray, band: float, s: FacadeSettings
) -> list[tuple[np.ndarray, np.ndarray, float]]:
    """The facade lines of a vertical scan: ``(u_B, centroid_B, sigma)`` for each side.

    Coordinates in the scan plane: ``h`` along the body's up projected on it, ``w`` across.
    On each side the densest offset ``w`` above ``min_height_m`` is the facade."""
    R = T_B_G[:3, :3]
    up_G = R.T @ up_B
    up_plane = np.array([up_G[0], up_G[1]])
    if np.linalg.norm(up_plane) < math.cos(math.radians(s.max_plane_tilt_deg)):
        return []
    up_plane /= np.linalg.norm(up_plane)
    across = np.array([-up_plane[1], up_plane[0]])
    xy = points_G[:, :2]
    h, w = xy @ up_plane, xy @ across
    lines = []
    for side in (1.0, -1.0):
        keep = (side * w > s.min_lateral_m) & (h > s.min_height_m) & (h < s.max_height_m)
        if keep.sum() < s.min_points:
            continue
        ws = w[keep]
        counts, edges = np.histogram(ws, np.arange(ws.min(), ws.max() + 2 * s.band_m, s.band_m))
        centre = edges[np.argmax(counts)] + 0.5 * s.band_m
        near = xy[keep][np.abs(ws - centre) < s.band_m]
        if near.shape[0] < s.min_points:
            continue
        line = robust_line_2d(near, band, s.min_points)
        if isinstance(line, int):
            continue
        c, d = line.centroid, line.direction
        upright = abs(d @ up_plane) >= math.cos(math.radians(MAX_LINE_TILT_DEG))
        if line.span < s.min_span_m or not upright:
            continue
        u_B = R @ np.array([d[0], d[1], 0.0])
        c_B = R @ np.array([c[0], c[1], 0.0]) + T_B_G[:3, 3]
        lines.append((u_B, c_B, max(line.sigma_angle, s.min_sigma_rad)))
    return lines


def _horizontal_direction(
    points_B: np.ndarray, centre_B: np.ndarray, up_B: np.ndarray, band: float, s: FacadeSettings
) -> np.ndarray | None:
    """The horizontal laser's line on the facade the vertical laser cut at ``centre_B``, as
    a unit direction in the body frame; None when it sees no straight facade there.

    Seen from above, the facade's line passes through the vertical cut's foot, so the
    direction is the one through that foot with the most points within ``band`` of
    it (parked cars in front of the facade are off that line)."""
    flat = points_B - np.outer(points_B @ up_B, up_B)
    foot = centre_B - (centre_B @ up_B) * up_B
    rel = flat - foot
    dist = np.linalg.norm(rel, axis=1)
    keep = (dist < s.wall_radius_m) & (dist > 0.5)
    if keep.sum() < s.min_points:
        return None
    rel, near = rel[keep], points_B[keep]
    candidates = rel / np.linalg.norm(rel, axis=1, keepdims=True)
    off = np.linalg.norm(np.cross(rel[None, :, :], candidates[:, None, :]), axis=2)
    inliers = off[np.argmax((off < band).sum(axis=1))] < band
    if inliers.sum() < s.min_points:
        return None
    line = near[inliers]
    mean = line.mean(axis=0)
    _, _, vt = np.linalg.svd(line - mean, full_matrices=False)
    if np.ptp((line - mean) @ vt[0]) < s.min_span_m:
        return None
    return vt[0]


def facade_lines(
    points_G: np.ndarray,
    T_B_G: np.ndarray,
    points_L: np.ndarray,
    T_B_L: np.ndarray,
    R_W_B: np.ndarray,
    range_sigma: float,
    settings: FacadeSettings,
) -> list[FacadeLine]:
    """The facades both lasers cut at a keyframe (de-skewed scans, predicted attitude;
    ``range_sigma`` the larger of the two lasers')."""
    up_B = R_W_B.T @ UP
    points_B = points_L @ T_B_L[:3, :3].T + T_B_L[:3, 3]
    band = settings.inlier_sigmas * range_sigma
    out = []
    for u_B, c_B, sigma in _vertical_lines(points_G, T_B_G, up_B, band, settings):
        v_B = _horizontal_direction(points_B, c_B, up_B, band, settings)
        if v_B is not None and abs(v_B @ up_B) < math.sin(math.radians(MAX_LINE_TILT_DEG)):
            out.append(FacadeLine(u_B, v_B, sigma))
    return out


def facade_residual(
    R_W_B: gtsam.Rot3, line: FacadeLine, jacobian: bool = False
) -> tuple[float, np.ndarray | None]:
    """``(e, H)``: ``e = n_W · (R_W_B u_B)``, how far the vertical cut leaves the facade
    (rad), and only if asked its 1×6 Jacobian in GTSAM's Pose3 tangent (rotation first;
    the translation does not enter).

    ``Rot3.rotate`` gives ``d(R x)/dδ`` for both lines; the normal ``n = z × w``,
    ``w = v_h/|v_h|`` the horizontal part of ``R v_B`` made unit, moves by
    ``z × (I − w wᵀ) d(v_h) / |v_h|``.
    """
    if not jacobian:
        u, v = R_W_B.rotate(line.u_B), R_W_B.rotate(line.v_B)
    else:
        H_u, H_v = np.zeros((3, 3), order="F"), np.zeros((3, 3), order="F")
        u = R_W_B.rotate(line.u_B, H_u, np.zeros((3, 3), order="F"))
        v = R_W_B.rotate(line.v_B, H_v, np.zeros((3, 3), order="F"))
    v_h = v - (v @ UP) * UP
    length = float(np.linalg.norm(v_h))
    w = v_h / length
    n = np.cross(UP, w)
    e = float(n @ u)
    if not jacobian:
        return e, None
    d_vh = H_v - np.outer(UP, UP @ H_v)
    d_n = np.cross(UP, d_vh - np.outer(w, w @ d_vh), axis=0) / length
    H = np.zeros((1, 6))
    H[0, :3] = u @ d_n + n @ H_u
    return e, H


def facade_factor(pose_key: int, line: FacadeLine, huber_k: float) -> gtsam.CustomFactor:
    """A robust CustomFactor on T_W_B for one facade line."""
    noise = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(huber_k),
        gtsam.noiseModel.Isotropic.Sigma(1, line.sigma_rad),
    )

    def error(_: gtsam.CustomFactor, values: gtsam.Values, H: list | None) -> np.ndarray:
        R = values.atPose3(pose_key).rotation()
        e, J = facade_residual(R, line, jacobian=H is not None)
        if H is not None:
            H[0] = J
        return np.array([e])

    return gtsam.CustomFactor(noise, [pose_key], error)

"""Chessboard corners in an image, in the stand's order (``CheckerboardStand.corners_O``).

OpenCV's classic detector is tried first, its sector-based detector
(``findChessboardCornersSB``) is the fall-back.  OpenCV may
list the grid from either end; the order is turned so that the first corner
is the top-left one in the image, and a mirrored grid (which no rigid pose
explains) is refused.  Every corner must then be an X-junction: the grey
levels on a small ring around it are point symmetric and alternate by
quadrant; the inner corners beside a marker printed in a corner square (or
under a glare, or an occluding finger) are not, and their sub-pixel positions
are biased, so they are dropped (docs/decisions/27-x-junction-corners.md).
Corners are undistorted before they are returned.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from hybridnav.datasets.sensors import CameraConfig
from hybridnav.datasets.stands import CheckerboardStand
from hybridnav.stages.calibrate.camera import to_grey, undistort_px
from hybridnav.stages.calibrate.config import CornerSettings
from hybridnav.stages.calibrate.observations import Rejected
from scipy.ndimage import map_coordinates

_SB_FLAGS = cv2.CALIB_CB_NORMALIZE_IMAGE
_CLASSIC_FLAGS = (
    cv2.CALIB_CB_ADAPTIVE_THRESH | cv2.CALIB_CB_NORMALIZE_IMAGE | cv2.CALIB_CB_FAST_CHECK
)
_SUBPIX = (cv2.TERM_CRITERIA_EPS | cv2.TERM_CRITERIA_COUNT, 50, 1e-4)


def find_corners_px(
    grey: np.ndarray, pattern: tuple[int, int], exhaustive: bool = False
) -> np.ndarray | None:
    """Raw (distorted) pixel positions of the inner corners, OpenCV order, or ``None``.

    The classic detector with its fast check goes first (a tenth of a second
    even on images without a board); the slower sector-based detector is the
    fall-back for boards the classic one misses (``exhaustive``: its slow, thorough
    search, seconds per image without a board).  Both end with ``cornerSubPix``.
    """
    found, corners = cv2.findChessboardCorners(grey, pattern, flags=_CLASSIC_FLAGS)
    if not found:
        flags = _SB_FLAGS | (cv2.CALIB_CB_EXHAUSTIVE | cv2.CALIB_CB_ACCURACY if exhaustive else 0)
        found, corners = cv2.findChessboardCornersSB(grey, pattern, flags=flags)
    if not found:
        return None
    corners = cv2.cornerSubPix(grey, corners.astype(np.float32), (5, 5), (-1, -1), _SUBPIX)
    return corners.reshape(-1, 2).astype(float)


RING_SAMPLES = 48
"""Grey levels sampled on the ring around a corner (a multiple of 4)."""


@dataclass(frozen=True)
class JunctionScores:
    """Per corner: the ring's correlation with itself turned by 180° and by 90°."""

    half_turn: np.ndarray
    quarter_turn: np.ndarray

    def is_x(self, settings: CornerSettings) -> np.ndarray:
        return (self.half_turn >= settings.min_symmetry) & (
            self.quarter_turn <= settings.max_quarter
        )


def junction_scores(
    grey: np.ndarray, px: np.ndarray, pattern: tuple[int, int], radius: float
) -> JunctionScores:
    """Symmetry scores of every corner (raw pixels, OpenCV order) of a ``pattern`` grid.

    The ring's radius is ``radius`` times the corner's mean distance to its grid
    neighbours, so it stays inside the four squares that meet there.
    """
    cols, rows = pattern
    grid = px.reshape(rows, cols, 2)
    dx = np.linalg.norm(np.diff(grid, axis=1), axis=2)
    dy = np.linalg.norm(np.diff(grid, axis=0), axis=2)
    acc = np.zeros((rows, cols))
    cnt = np.zeros((rows, cols))
    for d, sl_a, sl_b in ((dx, np.s_[:, :-1], np.s_[:, 1:]), (dy, np.s_[:-1, :], np.s_[1:, :])):
        for sl in (sl_a, sl_b):
            acc[sl] += d
            cnt[sl] += 1
    step = (acc / np.maximum(cnt, 1)).ravel()
    th = np.arange(RING_SAMPLES) * 2.0 * np.pi / RING_SAMPLES
    r = radius * step[:, None]
    x = px[:, 0:1] + r * np.cos(th)
    y = px[:, 1:2] + r * np.sin(th)
    g = np.asarray(grey, dtype=float)
    v = map_coordinates(g, [y.ravel(), x.ravel()], order=1, mode="nearest").reshape(x.shape)
    v = v - v.mean(axis=1, keepdims=True)
    v = v / np.maximum(np.linalg.norm(v, axis=1, keepdims=True), 1e-9)
    half = np.sum(v * np.roll(v, RING_SAMPLES // 2, axis=1), axis=1)
    quarter = np.sum(v * np.roll(v, RING_SAMPLES // 4, axis=1), axis=1)
    return JunctionScores(half, quarter)


def detect_corners(
    image: np.ndarray,
    camera: CameraConfig,
    stand: CheckerboardStand,
    exhaustive: bool = False,
    settings: CornerSettings | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Corners in O (N, 3) and their undistorted pixels (N, 2), in the stand's order;
    corners that are not X-junctions are left out.

    Raises:
        Rejected: no complete corner grid, a mirrored one, or too few X-junctions.
    """
    settings = settings or CornerSettings()
    cols, rows = stand.inner_corners
    grey = to_grey(image)
    px = find_corners_px(grey, (cols, rows), exhaustive)
    if px is None:
        raise Rejected(f"chessboard: no complete {cols}x{rows} corner grid in the image")
    if px[0].sum() > px[-1].sum():
        px = px[::-1].copy()
    row = px[cols - 1] - px[0]
    down = px[-1] - px[cols - 1]
    if row[0] * down[1] - row[1] * down[0] <= 0:
        raise Rejected("chessboard: corner grid seen mirrored (board seen from behind?)")
    keep = junction_scores(grey, px, (cols, rows), settings.ring_radius).is_x(settings)
    if keep.mean() < settings.min_kept_fraction:
        raise Rejected(
            f"chessboard: {int((~keep).sum())} of {len(keep)} corners are not X-junctions "
            "(glare, occlusion or a pattern that is not a chessboard)"
        )
    return stand.corners_O()[keep], undistort_px(px[keep], camera)

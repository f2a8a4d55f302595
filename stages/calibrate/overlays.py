"""Per-view overlay images: the laser points projected into the image through the estimate.

Green: laser points the segmentation put on the stand (or board); red: every
other return; yellow crosses: the edge points p2…p4 (board ends); blue
circles: the detected target points.  A good calibration puts the green
points on the plates and the crosses on the plate edges.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.records import CameraFrame
from hybridnav.datasets.sensors import CameraConfig
from hybridnav.stages.calibrate.camera import distort_project
from hybridnav.stages.calibrate.observations import View
from hybridnav.stages.calibrate.views import RawView

GREEN, RED, YELLOW, BLUE = (60, 220, 60), (40, 40, 230), (0, 230, 255), (255, 120, 0)
PNG_FAST = [
    cv2.IMWRITE_PNG_COMPRESSION,
    1,
    cv2.IMWRITE_PNG_STRATEGY,
    cv2.IMWRITE_PNG_STRATEGY_HUFFMAN_ONLY,
]
"""Huffman-only PNG: lossless, three times faster to write than zlib's default on noisy images."""


def _to_image(points_L: np.ndarray, T_C_L: np.ndarray, camera: CameraConfig) -> np.ndarray:
    p_C = points_L @ T_C_L[:3, :3].T + T_C_L[:3, 3]
    ahead = p_C[:, 2] > 0.05
    uv = distort_project(p_C[ahead], camera)
    w, h = camera.resolution
    keep = np.all(np.isfinite(uv), axis=1) & (np.abs(uv[:, 0]) < 4 * w) & (np.abs(uv[:, 1]) < 4 * h)
    return uv[keep]


def draw(
    image: np.ndarray,
    raw: RawView,
    view: View,
    T_C_L: np.ndarray,
    camera: CameraConfig,
    status: str,
    scale: float = 1.0,
) -> np.ndarray:
    """The overlay of one view as a BGR image, ``scale`` times the camera's resolution."""
    img = cv2.cvtColor(image, cv2.COLOR_GRAY2BGR) if image.ndim == 2 else image
    if img.dtype != np.uint8:
        img = cv2.normalize(img, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    if scale != 1.0:
        img = cv2.resize(img, None, fx=scale, fy=scale, interpolation=cv2.INTER_AREA)
    else:
        img = img.copy()

    def _px(q: np.ndarray) -> tuple[int, int]:
        return int(np.rint(q[0] * scale)), int(np.rint(q[1] * scale))

    if raw.scan is not None:
        pts = raw.scan.points
        pts = pts[np.all(np.isfinite(pts), axis=1)]
        for q in _to_image(np.column_stack([pts, np.zeros(len(pts))]), T_C_L, camera):
            cv2.circle(img, _px(q), 1, RED, -1, cv2.LINE_AA)
    if view.laser is not None:
        for seg in view.laser.segments.values():
            for q in _to_image(seg.points_L, T_C_L, camera):
                cv2.circle(img, _px(q), 2, GREEN, -1, cv2.LINE_AA)
        for edge in view.laser.edges.values():
            for q in _to_image(np.array([[*edge.point_L, 0.0]]), T_C_L, camera):
                cv2.drawMarker(img, _px(q), YELLOW, cv2.MARKER_CROSS, 14, 2)
    if view.target is not None:
        px = view.target.points_px
        xn = np.column_stack([px, np.ones(len(px))]) @ np.linalg.inv(camera.K).T
        for q in distort_project(xn, camera):
            cv2.circle(img, _px(q), 6, BLUE, 1, cv2.LINE_AA)
    cv2.putText(
        img, status[:110], (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 3, cv2.LINE_AA
    )
    cv2.putText(
        img, status[:110], (8, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.55, (255, 255, 255), 1, cv2.LINE_AA
    )
    return img


def write_overlays(
    folder: Path,
    frames: dict[int, CameraFrame],
    raws: list[RawView],
    views: list[View],
    T_C_L: np.ndarray,
    camera: CameraConfig,
    statuses: dict[int, str],
    scale: float = 1.0,
) -> int:
    """Write ``overlays/<t_ns>.png`` for every view whose image can be read; returns the count."""
    folder.mkdir(parents=True, exist_ok=True)
    written = 0
    for raw, view in zip(raws, views, strict=True):
        frame = frames.get(view.t_ns)
        if frame is None:
            continue
        try:
            image = frame.image()
        except DatasetError:
            continue
        img = draw(image, raw, view, T_C_L, camera, statuses.get(view.t_ns, ""), scale)
        cv2.imwrite(str(folder / f"{view.t_ns}.png"), img, PNG_FAST)
        written += 1
    return written

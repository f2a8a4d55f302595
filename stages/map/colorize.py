"""Colour map points from the camera, leaving hidden points uncoloured.

A point takes its colour from the camera frame nearest in time to its
observation in which it is visible.  Visibility through ``T_CL`` means: in
front of the camera, inside the image once projected with the lens model
(``cv2.projectPoints``, distortion included), and not hidden by a nearer
surface.  The hidden test is a z-buffer of the map's own points: every map
point observed near the frame's time is projected and splatted into a coarse
depth image with a radius that covers the gap to its neighbours (one voxel,
seen at its depth), so that the sparse laser points close into surfaces; a
point is visible when its depth is not beyond the buffer's depth at its pixel
by more than a tolerance.  A background point seen "between" the points of a
nearer pole or wall is therefore hidden, and stays uncoloured rather than
taking the pole's colour.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.geometry import invert_T
from hybridnav.datasets.pose_track import PoseTrack
from hybridnav.datasets.records import CameraFrame
from hybridnav.datasets.sensors import CameraConfig
from hybridnav.stages.map.config import MapConfig

NEAR_M = 0.1
"""Points closer to the camera than this are never coloured (behind the lens, on the rig)."""


@dataclass(frozen=True)
class Projection:
    """Points of the map as one camera frame sees them."""

    index: np.ndarray
    """Indices (into the map) of the points inside the image."""
    uv: np.ndarray
    """(M, 2) pixel coordinates (OpenCV: pixel centres at integers)."""
    depth: np.ndarray
    """(M,) z in the camera frame, metres."""


@dataclass
class ColorStats:
    """How the colouring went."""

    frames_used: int = 0
    frames_outside_trajectory: int = 0
    frames_unreadable: int = 0
    """Frames whose image could not be decoded (skipped; ingest decodes only the first)."""
    hidden: int = 0
    """Point-frame pairs rejected by the z-buffer (a point may be hidden in one frame and
    visible in another)."""


def normalised_bounds(camera: CameraConfig) -> tuple[float, float, float, float]:
    """Bounds of ``x/z`` and ``y/z`` that can land in the image (a pre-filter that keeps
    ``projectPoints`` away from the region where a polynomial lens model folds back)."""
    w, h = camera.resolution
    border = np.concatenate(
        [np.column_stack([np.linspace(-0.5, w - 0.5, 33), np.full(33, y)]) for y in (-0.5, h - 0.5)]
        + [
            np.column_stack([np.full(33, x), np.linspace(-0.5, h - 0.5, 33)])
            for x in (-0.5, w - 0.5)
        ]
    ).reshape(-1, 1, 2)
    if camera.distortion_model == "equidistant":
        norm = cv2.fisheye.undistortPoints(border, camera.K, camera.dist)
    else:
        norm = cv2.undistortPoints(border, camera.K, camera.dist, R=np.eye(3), P=np.eye(3))
    norm = norm.reshape(-1, 2)
    lo, hi = norm.min(axis=0), norm.max(axis=0)
    pad = 0.05 * (hi - lo)
    return lo[0] - pad[0], hi[0] + pad[0], lo[1] - pad[1], hi[1] + pad[1]


def project(
    camera: CameraConfig,
    bounds: tuple[float, float, float, float],
    T_C_W: np.ndarray,
    points_W: np.ndarray,
    max_depth: float,
) -> Projection:
    """Project map points into a frame whose camera pose is ``T_C_W``.

    The lens model is OpenCV's (``cv2.projectPoints``, ``cv2.fisheye.projectPoints``); a
    camera without distortion is projected by the pinhole formula directly, which is the
    same model and 100x faster than ``projectPoints`` on 10^5 points (measured here).

    Args:
        bounds: ``normalised_bounds(camera)``, computed once per camera.
        points_W: (M, 3) points; ``Projection.index`` indexes into them.
    """
    p_C = cv2.transform(points_W.reshape(-1, 1, 3), T_C_W[:3].astype(points_W.dtype))
    p_C = p_C.reshape(-1, 3)
    z = p_C[:, 2]
    x0, x1, y0, y1 = bounds
    keep = (z > NEAR_M) & (z < max_depth)
    keep &= (p_C[:, 0] > x0 * z) & (p_C[:, 0] < x1 * z)
    keep &= (p_C[:, 1] > y0 * z) & (p_C[:, 1] < y1 * z)
    idx = np.flatnonzero(keep)
    if len(idx) == 0:
        return Projection(idx, np.zeros((0, 2)), np.zeros(0))
    p_C = p_C[idx].astype(np.float64)
    if camera.distortion_model == "none":
        fx, fy, cx, cy = camera.intrinsics
        uv = np.column_stack([fx * p_C[:, 0] / p_C[:, 2] + cx, fy * p_C[:, 1] / p_C[:, 2] + cy])
    elif camera.distortion_model == "equidistant":
        zero = np.zeros(3)
        uv, _ = cv2.fisheye.projectPoints(p_C.reshape(-1, 1, 3), zero, zero, camera.K, camera.dist)
    else:
        uv, _ = cv2.projectPoints(p_C, np.zeros(3), np.zeros(3), camera.K, camera.dist)
    uv = uv.reshape(-1, 2)
    w, h = camera.resolution
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] < w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] < h - 0.5)
    return Projection(idx[inside], uv[inside], p_C[inside, 2])


def zbuffer(
    proj: Projection, shape_px: tuple[int, int], fx: float, spacing_m: float, config: MapConfig
) -> np.ndarray:
    """Coarse depth image (cells of ``zbuffer_cell_px``) of splatted points, inf where empty.

    Each point covers a disc of radius ``fx·spacing/z`` pixels (the gap to the next voxel,
    at least one cell), made by a minimum filter per radius class.
    """
    size = config.zbuffer_cell_px
    h, w = shape_px
    rows, cols = (h + size - 1) // size, (w + size - 1) // size
    ci = np.clip(np.floor((proj.uv + 0.5) / size).astype(int), 0, [cols - 1, rows - 1])
    radius = np.ceil(fx * spacing_m / proj.depth / size).astype(int)
    radius = np.clip(radius, 1, config.zbuffer_max_radius_cells)
    depth = proj.depth.astype(np.float32)
    out = np.full((rows, cols), np.inf, np.float32)
    for r in np.unique(radius):
        sel = radius == r
        z = np.full((rows, cols), np.inf, np.float32)
        np.minimum.at(z, (ci[sel, 1], ci[sel, 0]), depth[sel])
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
        z = cv2.erode(z, kernel, borderType=cv2.BORDER_CONSTANT, borderValue=np.inf)
        np.minimum(out, z, out=out)
    return out


def visible(proj: Projection, zbuf: np.ndarray, config: MapConfig) -> np.ndarray:
    """Mask of projected points not hidden behind the z-buffer's surface.

    The tolerance is loose (``depth_tolerance_rel``) because the splats also spread a
    surface seen at a grazing angle (the floor, a wall far ahead) over its own farther
    parts; an occluder less than that fraction nearer than the point goes unnoticed.
    """
    size = config.zbuffer_cell_px
    rows, cols = zbuf.shape
    ci = np.clip(np.floor((proj.uv + 0.5) / size).astype(int), 0, [cols - 1, rows - 1])
    front = zbuf[ci[:, 1], ci[:, 0]]
    return proj.depth <= front * (1.0 + config.depth_tolerance_rel) + config.depth_tolerance_m


REMAP_COLUMNS = 1024
"""``cv2.remap`` maps are at most 32767 long: sample positions are laid out in rows of this."""


def sample_rgb(image: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear RGB (uint8) of an 8/16-bit grey or BGR image at pixel positions ``uv``."""
    if image.dtype == np.uint16:
        image = (image >> 8).astype(np.uint8)
    n = len(uv)
    rows = max(1, -(-n // REMAP_COLUMNS))
    maps = np.zeros((2, rows * REMAP_COLUMNS), np.float32)
    maps[:, :n] = uv.T
    mx, my = (m.reshape(rows, REMAP_COLUMNS) for m in maps)
    vals = cv2.remap(image, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    vals = vals.reshape(rows * REMAP_COLUMNS, -1)[:n]
    if vals.shape[1] == 1:
        return np.repeat(vals, 3, axis=1).astype(np.uint8)
    return vals[:, ::-1].astype(np.uint8)


class FrameColorizer:
    """Colours a window of map points from one camera frame at a time.

    The caller holds the points observed near the frames being processed, sorted by
    time (``pts``, ``t_sorted``), with their colour and the time distance of the frame
    that gave it (``rgb``, ``best_dt``); ``apply`` updates those in place.  A point takes
    the colour of the frame nearest in time within ``color_max_dt_s`` in which it is
    visible; the z-buffer is made of the window's points observed within
    ``occluder_window_s`` of the frame and tested only on the points it could colour.
    """

    def __init__(self, camera: CameraConfig, track: PoseTrack, config: MapConfig) -> None:
        self.camera, self.track, self.config = camera, track, config
        self.T_B_C = np.asarray(camera.T_BS)
        self.bounds = normalised_bounds(camera)
        self.max_dt = round(config.color_max_dt_s * 1e9)
        self.occ_dt = max(round(config.occluder_window_s * 1e9), self.max_dt)
        """Points a frame's z-buffer is made of: observed within this of its time (ns)."""
        self.stats = ColorStats()

    def apply(
        self,
        frame: CameraFrame,
        pts: np.ndarray,
        t_sorted: np.ndarray,
        rgb: np.ndarray,
        best_dt: np.ndarray,
    ) -> None:
        """Colour the points of the window ``pts`` (float32, sorted by ``t_sorted``, ns)
        that ``frame`` sees better (nearer in time) than any frame so far."""
        config = self.config
        if not self.track.covers(np.array([frame.t_ns]))[0]:
            self.stats.frames_outside_trajectory += 1
            return
        lo, hi = np.searchsorted(t_sorted, [frame.t_ns - self.occ_dt, frame.t_ns + self.occ_dt + 1])
        if hi <= lo:
            return
        T_C_W = invert_T(self.track.poses_at(np.array([frame.t_ns]))[0] @ self.T_B_C)
        proj = project(self.camera, self.bounds, T_C_W, pts[lo:hi], config.color_max_depth_m)
        index = proj.index + lo
        dt = np.abs(t_sorted[index] - frame.t_ns).astype(float)
        wanted = (dt <= self.max_dt) & (dt < best_dt[index])
        if not np.any(wanted):
            return
        w, h = self.camera.resolution
        zbuf = zbuffer(proj, (h, w), self.camera.intrinsics[0], config.voxel_size_m, config)
        sel = np.flatnonzero(wanted)
        candidates = Projection(index[sel], proj.uv[sel], proj.depth[sel])
        seen = visible(candidates, zbuf, config)
        self.stats.hidden += int(np.count_nonzero(~seen))
        if not np.any(seen):
            return
        try:
            image = frame.image()
        except DatasetError:
            self.stats.frames_unreadable += 1
            return
        idx = candidates.index[seen]
        rgb[idx] = sample_rgb(image, candidates.uv[seen])
        best_dt[idx] = dt[sel[seen]]
        self.stats.frames_used += 1

"""Calibration views: camera frames with their scans, and what the stand looks like in each.

A view is one camera frame; its scans are those nearest in time to it, if
within half the smallest gap between frames (docs/interfaces.md).  Each view is
looked at twice, separately: the image gives the target (rings or corners
and the stand's pose), the averaged scans give the line segments.  The laser
feature points are then searched with what the image says (``Placement``),
so that they can be searched again once an estimate of ``T_CL`` exists.

The paper's valid-view rule: all four rings in the image and p2…p4 on the
laser line.  A view that fails keeps the reason, word for word, for
``calibration_views.csv``.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace

import numpy as np
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.progress import Progress, no_progress
from hybridnav.datasets.records import CameraFrame, LaserScan
from hybridnav.datasets.sensors import CameraConfig
from hybridnav.datasets.stands import CheckerboardStand
from hybridnav.stages.calibrate.checkerboard_corners import detect_corners
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.features import FINDERS
from hybridnav.stages.calibrate.observations import Rejected, TargetObservation, View
from hybridnav.stages.calibrate.placement import placement_for
from hybridnav.stages.calibrate.plate import target_observation
from hybridnav.stages.calibrate.rings import detect_rings
from hybridnav.stages.calibrate.segmentation import (
    AveragedScan,
    Segment,
    average_scans,
    join_occluded,
    segment_scan,
)


@dataclass(frozen=True)
class RawView:
    """A view before the laser features are searched: target, averaged scan, segments."""

    t_ns: int
    index: int
    n_scans: int
    target: TargetObservation | None
    image_reason: str | None
    scan: AveragedScan | None
    segments: tuple[Segment, ...]


def frames_with_scans(
    ds: Dataset, camera: str, laser: str
) -> list[tuple[CameraFrame, list[LaserScan]]]:
    """Every frame of ``camera`` with the scans of ``laser`` that belong to it."""
    frames = list(ds.frames(camera))
    if not frames:
        return []
    t = np.array([f.t_ns for f in frames], dtype=np.int64)
    gaps = np.diff(t)
    half = int(gaps.min() // 2) if len(gaps) else 10**18
    groups: list[list[LaserScan]] = [[] for _ in frames]
    for scan in ds.scans(laser):
        k = int(np.searchsorted(t, scan.t_ns))
        best = min(
            (j for j in (k - 1, k) if 0 <= j < len(t)), key=lambda j: abs(int(t[j]) - scan.t_ns)
        )
        if abs(int(t[best]) - scan.t_ns) <= half:
            groups[best].append(scan)
    return list(zip(frames, groups, strict=True))


def observe_target(
    image: np.ndarray, camera: CameraConfig, stand, config: CalibrateConfig
) -> TargetObservation:
    if isinstance(stand, CheckerboardStand):
        points_O, points_px = detect_corners(
            image, camera, stand, config.chessboard_exhaustive, config.corners
        )
        fit = np.zeros(len(points_O))
    else:
        det = detect_rings(image, camera, stand, config.rings)
        points_O = stand.ring_centres_O()
        points_px = det.centres_px
        fit = np.array([r.fit_rms_px for r in det.rings])
    return target_observation(points_O, points_px, camera.K, fit)


def observe(
    ds: Dataset,
    config: CalibrateConfig,
    progress: Callable[[int, str], Progress] = no_progress,
) -> list[RawView]:
    """Detect the target in every frame and segment every view's scans."""
    camera = ds.cameras[config.camera]
    laser = ds.lasers[config.laser]
    stand = ds.info.stand
    pairs = frames_with_scans(ds, config.camera, config.laser)
    bar = progress(len(pairs), "calibration views")
    out = []
    for i, (frame, scans) in enumerate(pairs):
        target, reason = None, None
        try:
            target = observe_target(frame.image(), camera, stand, config)
        except Rejected as exc:
            reason = str(exc)
        except DatasetError as exc:
            reason = f"image: {exc.problem}"
        scan, segments = None, ()
        if scans:
            scan = average_scans(scans, laser.range_sigma)
            pieces = segment_scan(scan, config.laser_settings)
            segments = tuple(join_occluded(scan, pieces, config.laser_settings))
        out.append(RawView(frame.t_ns, i, len(scans), target, reason, scan, segments))
        bar.advance()
    bar.close()
    return out


def find_features(
    raw: list[RawView],
    stand,
    T_C_L: np.ndarray | None,
    config: CalibrateConfig,
    estimate: bool = False,
) -> list[View]:
    """The valid-view rule applied to every view, with the laser features searched.

    ``T_C_L`` guides the search: a nominal mounting (loose tolerance) or, with
    ``estimate``, a first calibration (``LaserSettings.estimate_plane_tol_m``).
    """
    tolerance = config.laser_settings.estimate_plane_tol_m if estimate else None
    finder = FINDERS[stand.type]
    views = []
    for rv in raw:
        base = View(rv.t_ns, rv.index, rv.n_scans)
        if rv.image_reason is not None or rv.target is None:
            views.append(replace(base, reason=rv.image_reason or "image: no target"))
            continue
        if rv.scan is None:
            views.append(
                replace(base, target=rv.target, reason="laser: no scan near the image time")
            )
            continue
        placement = placement_for(stand, rv.target.T_C_O, T_C_L, tolerance)
        try:
            laser_obs = finder(rv.scan, list(rv.segments), stand, placement, config.laser_settings)
        except Rejected as exc:
            views.append(replace(base, target=rv.target, reason=str(exc)))
            continue
        views.append(replace(base, target=rv.target, laser=laser_obs))
    return views

"""The hybrid sensor's front end: camera and lasers turned into factors, keyframe by keyframe.

At keyframe k (an image time when the camera is used, else a scan time) the
horizontal laser's scan nearest in time (within ``max_scan_image_offset_s``) is
de-skewed to the keyframe time with the IMU-predicted motion, and handed to
three parts in turn:

1. laser odometry (``laser_odometry.py``): scan-matching factors to the previous
   and older keyframes' scans;
2. camera tracks (``camera_tracks.py``): the scan projected into the image,
   features tracked and turned into hybrid, projection or smart factors;
3. the ground laser (``ground_laser.py``): a vertical laser's ground line and
   the facades both lasers see.

Whatever is missing is skipped and counted, never fatal: an unreadable image
or one without features, a scan too far in time from the image (a time
offset, or a laser dropout), a refused ICP match, a missing extrinsic.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.sensors import CameraConfig, LaserConfig
from hybridnav.stages.fuse.camera_tracks import CameraTracks
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.graph import FusionGraph
from hybridnav.stages.fuse.ground_laser import GroundLaser
from hybridnav.stages.fuse.laser import DeskewedScan, ScanCursor, nearest_deskewed
from hybridnav.stages.fuse.laser_odometry import LaserOdometry
from hybridnav.stages.fuse.motion import MotionModel
from hybridnav.stages.fuse.solver import IncrementalSolver
from hybridnav.stages.fuse.visual import VisualFactors

DEFAULT_RANGE_SIGMA_M = 0.01
"""Range noise of hybrid factors when the dataset has no laser to declare one."""


@dataclass(frozen=True)
class SensorRig:
    """Which camera and laser the front end uses, and how they sit on the body."""

    camera_name: str | None = None
    camera: CameraConfig | None = None
    laser_name: str | None = None
    laser: LaserConfig | None = None
    T_B_L: np.ndarray | None = None
    T_C_L: np.ndarray | None = None
    ground_name: str | None = None
    """The laser that sees the ground below the body (ground factors), if any."""
    T_B_G: np.ndarray | None = None
    notes: list[str] = field(default_factory=list)


class SensorFrontend:
    """Implements the estimator's ``Frontend`` protocol for a dataset's camera and lasers."""

    def __init__(self, dataset: Dataset, rig: SensorRig, config: FuseConfig) -> None:
        self.rig, self.config = rig, config
        f = config.factors
        self.cursor: ScanCursor | None = None
        self.odometry: LaserOdometry | None = None
        if rig.laser is not None and rig.T_B_L is not None:
            self.cursor = ScanCursor(dataset.scans(rig.laser_name))
            self.odometry = LaserOdometry(rig.T_B_L, config)
        self.camera: CameraTracks | None = None
        if rig.camera is not None and rig.camera_name is not None and (f.hybrid or f.bearing):
            sigma = rig.laser.range_sigma if rig.laser is not None else DEFAULT_RANGE_SIGMA_M
            self.camera = CameraTracks(
                dataset, rig.camera_name, rig.camera, rig.T_C_L, sigma, config
            )
        self.ground: GroundLaser | None = None
        if f.ground and rig.ground_name is not None and rig.T_B_G is not None:
            self.ground = GroundLaser(
                ScanCursor(dataset.scans(rig.ground_name)),
                dataset.lasers[rig.ground_name].range_sigma,
                rig.T_B_G,
                config,
            )
        self.keyframes_without_scan = 0

    @property
    def visual(self) -> VisualFactors | None:
        """The camera's visual factors (hybrid factors per keyframe), if the camera is used."""
        return self.camera.visual if self.camera is not None else None

    @property
    def counts(self) -> dict[str, int]:
        """What the front end skipped, by reason."""
        cam = self.camera
        return {
            "frames_unreadable": cam.frames_unreadable if cam is not None else 0,
            "frames_without_features": cam.frames_without_features if cam is not None else 0,
            "keyframes_without_scan": self.keyframes_without_scan,
        }

    def anchor_times(self) -> np.ndarray | None:
        """Image times when the camera is used; otherwise any time (the nearest scan is used)."""
        if self.camera is not None and self.camera.frames:
            return np.array(sorted(self.camera.frames), dtype=np.int64)
        return None

    def prepare(self, times: np.ndarray, factorization: str) -> None:
        """The keyframe schedule, so that images can be decoded ahead of use, and the
        solver's factorisation."""
        if self.camera is not None:
            self.camera.prepare([int(t) for t in times])
            self.camera.visual.use_factorization(factorization)

    def notes(self) -> list[str]:
        out = list(self.rig.notes)
        if self.camera is not None:
            out += self.camera.notes
        for key, n in self.counts.items():
            if n:
                out.append(f"{key.replace('_', ' ')}: {n}")
        if self.camera is not None and any(self.camera.tracker.rejected.values()):
            out.append(f"feature tracks rejected: {self.camera.tracker.rejected}")
        return out

    def close(self) -> None:
        if self.camera is not None:
            self.camera.close()

    def on_keyframe(
        self, k: int, t_ns: int, motion: MotionModel, graph: FusionGraph, solver: IncrementalSolver
    ) -> None:
        pose_k = motion.pose_at(t_ns)
        scan = self._scan(t_ns, motion, graph)
        if scan is not None and self.odometry is not None and self.config.factors.scan_matching:
            self.odometry.on_keyframe(k, t_ns, scan, motion, pose_k, graph, solver)
        if self.camera is not None:
            self.camera.on_keyframe(k, t_ns, scan, motion, pose_k, graph, solver)
        if self.ground is not None:
            self.ground.on_keyframe(
                k, t_ns, motion, pose_k, graph, scan, self.rig.T_B_L, self.rig.laser
            )

    def _scan(self, t_ns: int, motion: MotionModel, graph: FusionGraph) -> DeskewedScan | None:
        """The horizontal laser's scan nearest the keyframe, de-skewed to it (or None)."""
        if self.cursor is None or self.rig.T_B_L is None:
            return None
        tolerance = round(self.config.hybrid.max_scan_image_offset_s * 1e9)
        scan = nearest_deskewed(self.cursor, self.rig.T_B_L, t_ns, motion, tolerance)
        if scan is None:
            self.keyframes_without_scan += 1
            graph.skip("scan_matching", "no scan near the keyframe time")
            if self.camera is not None:
                graph.skip("hybrid", "no scan near the image time (laser dropout or time offset)")
        return scan

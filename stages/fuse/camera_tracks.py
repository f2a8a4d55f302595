"""Camera tracks: images decoded ahead, features tracked keyframe to keyframe, visual factors.

At keyframe k the horizontal laser's scan (if any) is projected into the image
through ``T_C_L`` (``laserline.py``); features are tracked into the image, KLT
started at IMU-predicted positions (``tracks.py``), and become hybrid,
projection or smart factors (``visual.py``).  An unreadable image or one
without features is skipped and counted.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor

import cv2
import gtsam
import numpy as np
from gtsam.symbol_shorthand import L
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.geometry import invert_T
from hybridnav.datasets.records import CameraFrame
from hybridnav.datasets.sensors import CameraConfig
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.graph import FusionGraph
from hybridnav.stages.fuse.laser import DeskewedScan
from hybridnav.stages.fuse.laserline import LaserLine, line_mask, project_scan
from hybridnav.stages.fuse.motion import MotionModel
from hybridnav.stages.fuse.solver import IncrementalSolver
from hybridnav.stages.fuse.tracks import FeatureTracker, Track, undistort
from hybridnav.stages.fuse.visual import VisualFactors

DEFAULT_DEPTH_M = 10.0
PREFETCH = 2


class CameraTracks:
    """Feature tracks of one camera and the visual factors they make."""

    def __init__(
        self,
        dataset: Dataset,
        camera_name: str,
        camera: CameraConfig,
        T_C_L: np.ndarray | None,
        range_sigma: float,
        config: FuseConfig,
    ) -> None:
        self.camera, self.T_C_L, self.config = camera, T_C_L, config
        self.frames = _frames_until(dataset, camera_name, config.max_duration_s)
        self.tracker = FeatureTracker(camera, config.frontend)
        self.visual = VisualFactors(camera, np.asarray(camera.T_BS), range_sigma, config)
        self.previous_pose: gtsam.Pose3 | None = None
        self.frames_unreadable = 0
        self.frames_without_features = 0
        self.notes: list[str] = []
        """Frames skipped, with the reason."""
        self._pool = ThreadPoolExecutor(max_workers=1)
        self._pending: dict[int, Future] = {}
        self._times: list[int] = []

    def prepare(self, times: list[int]) -> None:
        """The keyframe times, so that images can be decoded ahead of use."""
        self._times = times

    def close(self) -> None:
        self._pool.shutdown(wait=True)

    def _image(self, k: int) -> np.ndarray | None:
        for j in range(k, min(k + PREFETCH + 1, len(self._times))):
            t = self._times[j]
            if j not in self._pending and t in self.frames:
                self._pending[j] = self._pool.submit(self.frames[t].image)
        future = self._pending.pop(k, None)
        if future is None:
            return None
        try:
            return future.result()
        except DatasetError as exc:
            self.notes.append(f"frame skipped: {exc}")
            self.frames_unreadable += 1
            return None

    def on_keyframe(
        self,
        k: int,
        t_ns: int,
        scan: DeskewedScan | None,
        motion: MotionModel,
        pose_k: gtsam.Pose3,
        graph: FusionGraph,
        solver: IncrementalSolver,
    ) -> None:
        """Track features into keyframe k's image and add their factors."""
        try:
            self._keyframe(k, t_ns, scan, motion, pose_k, graph, solver)
        finally:
            self.previous_pose = pose_k

    def _keyframe(
        self,
        k: int,
        t_ns: int,
        scan: DeskewedScan | None,
        motion: MotionModel,
        pose_k: gtsam.Pose3,
        graph: FusionGraph,
        solver: IncrementalSolver,
    ) -> None:
        image = self._image(k)
        if image is None:
            ended = self.tracker.reset()
            self.visual.keyframe(k, t_ns, [], ended, None, pose_k, graph)
            return
        line = None
        if scan is not None and self.T_C_L is not None:
            line = project_scan(scan, self.T_C_L, self.camera)
        priority = None
        if line is not None and len(line) > 1:
            priority = line_mask(line, image.shape[:2], self.config.frontend.line_band_px)
        initial = self._predict(line, motion, pose_k, solver)
        seen, ended = self.tracker.step(image, initial, priority)
        if not seen:
            self.frames_without_features += 1
        self.visual.keyframe(
            k, t_ns, seen, ended, line, pose_k, graph, lambda j: _point_or_none(solver, L(j))
        )

    def _predict(
        self,
        line: LaserLine | None,
        motion: MotionModel,
        pose_k: gtsam.Pose3,
        solver: IncrementalSolver,
    ) -> np.ndarray | None:
        """Where the live tracks should appear at keyframe k (for KLT's initial flow)."""
        tracks: list[Track] = self.tracker.tracks
        camera = self.camera
        if not tracks or self.previous_pose is None or motion.state is None:
            return None
        T_B_C = np.asarray(camera.T_BS)
        T_W_Ck = pose_k.matrix() @ T_B_C
        T_W_Cp = motion.state.pose().matrix() @ T_B_C
        depth = DEFAULT_DEPTH_M
        if line is not None and len(line):
            depth = float(np.median(line.p_C[:, 2]))
        uv = np.array([t.uv for t in tracks])
        rays = (
            np.column_stack([undistort(uv, camera), np.ones(len(tracks))])
            @ np.linalg.inv(camera.K).T
        )
        p_W = (rays * depth) @ T_W_Cp[:3, :3].T + T_W_Cp[:3, 3]
        for i, t in enumerate(tracks):
            if t.landmark is not None:
                estimate = _point_or_none(solver, L(t.landmark))
                if estimate is not None:
                    p_W[i] = estimate
        T_Ck_W = invert_T(T_W_Ck)
        p_C = p_W @ T_Ck_W[:3, :3].T + T_Ck_W[:3, 3]
        predicted = uv.copy()
        front = p_C[:, 2] > 0.1
        if front.any():
            proj, _ = cv2.projectPoints(p_C[front], np.zeros(3), np.zeros(3), camera.K, camera.dist)
            predicted[front] = proj.reshape(-1, 2)
        return predicted


def _point_or_none(solver: IncrementalSolver, key: int) -> np.ndarray | None:
    """A landmark's current estimate, or None when the solver does not hold it (any more)."""
    try:
        return np.asarray(solver.point(key))
    except (RuntimeError, IndexError):  # not (yet, or any more) in the solver
        return None


def _frames_until(ds: Dataset, camera: str, max_duration_s: float | None) -> dict[int, CameraFrame]:
    """The camera's frames by time (lazy images), only the first ``max_duration_s`` if set."""
    frames: dict[int, CameraFrame] = {}
    first = None
    for frame in ds.frames(camera):
        first = frame.t_ns if first is None else first
        if max_duration_s is not None and (frame.t_ns - first) * 1e-9 > max_duration_s + 5.0:
            break
        frames[frame.t_ns] = frame
    return frames

"""The hybrid sensor's front end: camera and laser turned into factors, keyframe by keyframe.

At keyframe k (an image time when the camera is used, else a scan time):

1. the scan nearest in time (within ``max_scan_image_offset_s``) is de-skewed
   to the keyframe time with the IMU-predicted motion;
2. it is matched to the previous keyframe's scan (ICP, ``scanmatch.py``),
   starting from the predicted relative motion → a between-pose factor, unless
   ICP moved that motion farther than ICP and the prediction can both be wrong
   (the prediction gate); then to the scans of a few keyframes before that
   (``older_keyframes``), each started from the chain of matches in between;
3. its points are projected into the image through ``T_C_L`` (``laserline.py``);
4. features are tracked into the image, KLT started at IMU-predicted positions
   (``tracks.py``), and become hybrid, projection or smart factors (``visual.py``).

Whatever is missing is skipped and counted, never fatal: an unreadable image
or one without features, a scan too far in time from the image (a time
offset, or a laser dropout), a refused ICP match, a missing extrinsic.
"""

from __future__ import annotations

from concurrent.futures import Future, ThreadPoolExecutor
from dataclasses import dataclass, field
from itertools import pairwise

import cv2
import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, V, X
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.geometry import invert_T
from hybridnav.datasets.records import CameraFrame
from hybridnav.datasets.sensors import CameraConfig, LaserConfig
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.facades import facade_factor, facade_lines
from hybridnav.stages.fuse.graph import FusionGraph
from hybridnav.stages.fuse.ground import GroundPlanes, fit_ground_line
from hybridnav.stages.fuse.laser import DeskewedScan, ScanCursor, deskew
from hybridnav.stages.fuse.laserline import LaserLine, line_mask, project_scan
from hybridnav.stages.fuse.motion import MotionModel
from hybridnav.stages.fuse.scanmatch import (
    PlanarScan,
    ScanMatch,
    between_factor,
    level_frame,
    match_scans,
    planar_scan,
    prediction_chi2,
)
from hybridnav.stages.fuse.solver import IncrementalSolver
from hybridnav.stages.fuse.tracks import FeatureTracker, Track, undistort
from hybridnav.stages.fuse.visual import VisualFactors

DEFAULT_DEPTH_M = 10.0
PREFETCH = 2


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


@dataclass
class _KeyframeScan:
    k: int
    scan: PlanarScan
    T_B_F: np.ndarray
    """Where the scan's level frame was on the body (by the keyframe's predicted attitude)."""
    to_previous: tuple[np.ndarray, np.ndarray] | None = None
    """The accepted match to the previous keyframe's scan, ``T_Fprev_F`` and its 6×6
    covariance (left, in Fprev): the links of the chain that predicts older matches."""


class SensorFrontend:
    """Implements the estimator's ``Frontend`` protocol for a dataset's camera and laser."""

    def __init__(self, dataset: Dataset, rig: SensorRig, config: FuseConfig) -> None:
        self.rig, self.config = rig, config
        f = config.factors
        self.use_camera = rig.camera is not None and (f.hybrid or f.bearing)
        self.use_laser = rig.laser is not None and rig.T_B_L is not None
        self.frames: dict[int, CameraFrame] = {}
        if self.use_camera and rig.camera_name is not None:
            self.frames = _frames_until(dataset, rig.camera_name, config.max_duration_s)
        self.cursor = ScanCursor(dataset.scans(rig.laser_name)) if self.use_laser else None
        self.ground: tuple[ScanCursor, float, GroundPlanes] | None = None
        if f.ground and rig.ground_name is not None and rig.T_B_G is not None:
            self.ground = (
                ScanCursor(dataset.scans(rig.ground_name)),
                dataset.lasers[rig.ground_name].range_sigma,
                GroundPlanes(config.ground),
            )
        self.tracker = FeatureTracker(rig.camera, config.frontend) if rig.camera else None
        self.visual = None
        if self.use_camera and rig.camera is not None:
            sigma = rig.laser.range_sigma if rig.laser is not None else 0.01
            T_B_C = np.asarray(rig.camera.T_BS)
            self.visual = VisualFactors(rig.camera, T_B_C, sigma, config)
        self.recent: list[_KeyframeScan] = []
        """The latest keyframes' scans, newest first (the previous one and older ones)."""
        self.previous_pose: gtsam.Pose3 | None = None
        self.matches: list[tuple[int, int, np.ndarray, float, float]] = []
        """Accepted scan matches: keyframes i, j, ``T_Li_Lj``, ICP fitness and RMSE."""
        self.refused: list[tuple[int, int, np.ndarray, float, float]] = []
        """Matches the prediction gate refused, in the same form: the laser clock check
        reads them too (a late laser's matches are the ones that contradict the IMU)."""
        self.counts = {
            "frames_unreadable": 0,
            "frames_without_features": 0,
            "keyframes_without_scan": 0,
        }
        self._notes = list(rig.notes)
        self._pool = ThreadPoolExecutor(max_workers=1)
        self._pending: dict[int, Future] = {}
        self._times: list[int] = []

    def anchor_times(self) -> np.ndarray | None:
        """Image times when the camera is used; otherwise any time (the nearest scan is used)."""
        if self.use_camera and self.frames:
            return np.array(sorted(self.frames), dtype=np.int64)
        return None

    def prepare(self, times: np.ndarray, factorization: str) -> None:
        """The keyframe schedule, so that images can be decoded ahead of use, and the
        solver's factorisation."""
        self._times = [int(t) for t in times]
        if self.visual is not None:
            self.visual.use_factorization(factorization)

    def notes(self) -> list[str]:
        out = list(self._notes)
        for key, n in self.counts.items():
            if n:
                out.append(f"{key.replace('_', ' ')}: {n}")
        if self.tracker is not None and any(self.tracker.rejected.values()):
            out.append(f"feature tracks rejected: {self.tracker.rejected}")
        return out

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
            self._notes.append(f"frame skipped: {exc}")
            self.counts["frames_unreadable"] += 1
            return None

    def on_keyframe(
        self, k: int, t_ns: int, motion: MotionModel, graph: FusionGraph, solver: IncrementalSolver
    ) -> None:
        pose_k = motion.pose_at(t_ns)
        scan = self._scan(k, t_ns, motion, graph)
        if scan is not None and self.config.factors.scan_matching:
            assert self.rig.T_B_L is not None
            T_L_F = level_frame(pose_k.rotation().matrix() @ self.rig.T_B_L[:3, :3])
            points_F = scan.points_L @ T_L_F[:3, :3]
            current = _KeyframeScan(k, planar_scan(points_F), self.rig.T_B_L @ T_L_F)
            self._match(current, t_ns, motion, pose_k, graph, solver)
            self._match_older(current, graph)
            keep = self.config.scan_matching.older_keyframes + 1
            self.recent = [current, *self.recent][:keep]
        if self.use_camera:
            self._camera(k, t_ns, scan, motion, pose_k, graph, solver)
        if self.ground is not None:
            self._vertical(k, t_ns, motion, pose_k, graph, scan)
        self.previous_pose = pose_k

    def _vertical(
        self,
        k: int,
        t_ns: int,
        motion: MotionModel,
        pose_k: gtsam.Pose3,
        graph: FusionGraph,
        horizontal: DeskewedScan | None,
    ) -> None:
        """The vertical laser's factors: the ground line under the body, and the facades
        it cuts where the horizontal laser's scan sees them too."""
        assert self.ground is not None and self.rig.T_B_G is not None
        cursor, sigma, planes = self.ground
        scan = self._nearest_deskewed(cursor, self.rig.T_B_G, t_ns, motion)
        if scan is None:
            graph.skip("ground", "no ground-laser scan near the keyframe time")
            return
        R_W_B = pose_k.rotation().matrix()
        if self.config.factors.facades and horizontal is not None:
            assert self.rig.T_B_L is not None and self.rig.laser is not None
            settings = self.config.facades
            lines = facade_lines(
                scan.points_L,
                self.rig.T_B_G,
                horizontal.points_L,
                self.rig.T_B_L,
                R_W_B,
                max(sigma, self.rig.laser.range_sigma),
                settings,
            )
            for facade in lines:
                graph.add("facade", facade_factor(X(k), facade, settings.huber_k))
            if not lines:
                graph.skip("facade", "no facade seen by both lasers")
        line = fit_ground_line(scan.points_L, self.rig.T_B_G, R_W_B, sigma, self.config.ground)
        if isinstance(line, str):
            graph.skip("ground", line)
            return
        planes.observe(k, t_ns, pose_k, line, graph)

    def _scan(self, k: int, t_ns: int, motion: MotionModel, graph: FusionGraph):
        if self.cursor is None or self.rig.T_B_L is None:
            return None
        scan = self._nearest_deskewed(self.cursor, self.rig.T_B_L, t_ns, motion)
        if scan is None:
            self.counts["keyframes_without_scan"] += 1
            graph.skip("scan_matching", "no scan near the keyframe time")
            if self.use_camera:
                graph.skip("hybrid", "no scan near the image time (laser dropout or time offset)")
        return scan

    def _nearest_deskewed(
        self, cursor: ScanCursor, T_B_S: np.ndarray, t_ns: int, motion: MotionModel
    ) -> DeskewedScan | None:
        """The scan nearest the keyframe time (within ``max_scan_image_offset_s``), de-skewed
        to it; None when the laser has none that close."""
        raw = cursor.nearest(t_ns, round(self.config.hybrid.max_scan_image_offset_s * 1e9))
        return None if raw is None else deskew(raw, motion, T_B_S, t_ns)

    def _match(
        self,
        current: _KeyframeScan,
        t_ns: int,
        motion: MotionModel,
        pose_k: gtsam.Pose3,
        graph: FusionGraph,
        solver: IncrementalSolver,
    ) -> None:
        prev, k = (self.recent[0] if self.recent else None), current.k
        if prev is None or prev.k != k - 1 or motion.state is None:
            if k > 0:
                graph.skip("scan_matching", "previous keyframe has no scan")
            return
        T_ab = motion.state.pose().between(pose_k).matrix()
        init = invert_T(prev.T_B_F) @ T_ab @ current.T_B_F
        match = match_scans(prev.scan, current.scan, init, self.config.scan_matching)
        if isinstance(match, str):
            graph.skip("scan_matching", match)
            return
        factor, entry = self._factor(match, prev, current)
        dt = (t_ns - motion.t_ns) * 1e-9
        if self._against_prediction(k, match, init, dt, prev.T_B_F, motion, solver):
            graph.skip("scan_matching", "ICP correction inconsistent with the IMU prediction")
            self.refused.append(entry)
            return
        graph.add("scan_matching", factor)
        self.matches.append(entry)
        current.to_previous = (match.T_t_s, np.linalg.inv(match.information))

    def _factor(
        self, match: ScanMatch, target: _KeyframeScan, source: _KeyframeScan
    ) -> tuple[gtsam.BetweenFactorPose3, tuple[int, int, np.ndarray, float, float]]:
        """The between factor of a match, and its entry in ``matches`` (in the laser frame)."""
        factor = between_factor(
            match,
            X(target.k),
            X(source.k),
            target.T_B_F,
            source.T_B_F,
            self.config.scan_matching.huber_k,
        )
        T_B_L = self.rig.T_B_L
        assert T_B_L is not None
        T_L = invert_T(T_B_L) @ factor.measured().matrix() @ T_B_L
        return factor, (target.k, source.k, T_L, match.fitness, match.rmse_m)

    def _match_older(self, current: _KeyframeScan, graph: FusionGraph) -> None:
        """Match the scan to the older keyframes' scans in ``recent``, nearest first, while
        ICP accepts them within ``max_older_m``.  A chain of consecutive matches adds up
        their errors; a match across it does not.  Each ICP starts from the chain of
        accepted matches in between (refined already, so the Cauchy ICP alone) and is
        refused when it moves that chain farther than both can be wrong
        (``prediction_gate_chi2``, with the chain's covariance: its matches' covariances
        carried through the transforms after them)."""
        if current.to_previous is None:
            return
        settings = self.config.scan_matching
        limit = settings.prediction_gate_chi2
        init, cov = current.to_previous
        for newer, older in pairwise(self.recent):
            if newer.to_previous is None:
                return
            T_step, cov_step = newer.to_previous
            Ad = gtsam.Pose3(T_step).AdjointMap()
            init, cov = T_step @ init, cov_step + Ad @ cov @ Ad.T
            if np.hypot(*init[:2, 3]) > settings.max_older_m:
                return
            match = match_scans(older.scan, current.scan, init, settings, least_squares_first=False)
            if isinstance(match, str):
                return
            if limit is not None and prediction_chi2(match, init, cov[3:5, 3:5]) > limit:
                graph.skip("scan_matching", "match to an older scan inconsistent with the chain")
                continue
            factor, entry = self._factor(match, older, current)
            graph.add("scan_matching", factor)
            self.matches.append(entry)

    def _against_prediction(
        self,
        k: int,
        match: ScanMatch,
        init: np.ndarray,
        dt: float,
        T_B_F: np.ndarray,
        motion: MotionModel,
        solver: IncrementalSolver,
    ) -> bool:
        """Whether the match moved the predicted motion farther than ICP and the prediction
        can both be wrong (``prediction_gate_chi2``).  The prediction's uncertainty over
        one interval is the previous keyframe's velocity covariance times the interval,
        from the newest of the two keyframes before that the solver holds; without a
        velocity covariance (no IMU, or before the first update) there is no gate.  The
        marginal is only computed when ICP's own covariance would refuse the match."""
        limit = self.config.scan_matching.prediction_gate_chi2
        if limit is None or motion.state is None:
            return False
        if prediction_chi2(match, init, np.zeros((2, 2))) <= limit:
            return False
        held = [V(j) for j in (k - 1, k - 2) if j >= 0 and solver.holds(V(j))]
        if not held:
            return False
        R_W_F = motion.state.pose().rotation().matrix() @ T_B_F[:3, :3]
        cov_v = R_W_F.T @ solver.marginal(held[0]) @ R_W_F
        return prediction_chi2(match, init, dt * dt * cov_v[:2, :2]) > limit

    def _camera(
        self,
        k: int,
        t_ns: int,
        scan: DeskewedScan | None,
        motion: MotionModel,
        pose_k: gtsam.Pose3,
        graph: FusionGraph,
        solver: IncrementalSolver,
    ) -> None:
        assert self.tracker is not None and self.visual is not None and self.rig.camera
        image = self._image(k)
        if image is None:
            ended = self.tracker.reset()
            self.visual.keyframe(k, t_ns, [], ended, None, pose_k, graph)
            return
        line = None
        if scan is not None and self.rig.T_C_L is not None:
            line = project_scan(scan, self.rig.T_C_L, self.rig.camera)
        priority = None
        if line is not None and len(line) > 1:
            priority = line_mask(line, image.shape[:2], self.config.frontend.line_band_px)
        initial = self._predict(line, motion, pose_k, solver)
        seen, ended = self.tracker.step(image, initial, priority)
        if not seen:
            self.counts["frames_without_features"] += 1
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
        tracks: list[Track] = self.tracker.tracks if self.tracker else []
        camera = self.rig.camera
        if not tracks or camera is None or self.previous_pose is None or motion.state is None:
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

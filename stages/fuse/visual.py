"""Camera factors from feature tracks: hybrid bearing–range, projection and smart factors.

Per keyframe, every tracked feature becomes one of:

* **hybrid** — it lies on the projected laser line: bearing from the camera,
  range from the laser (``factors.hybrid_factor`` on ``X(k)`` and ``L(j)``).
  Its first hybrid measurement creates the landmark ``L(j)`` at the measured
  3D point, and the track's earlier camera-only views become projection
  factors on it;
* **projection** — a feature of a hybrid landmark seen off the line:
  GTSAM's ``GenericProjectionFactorCal3_S2`` with the body→camera extrinsic;
* **smart** — a track that never touched the line: its views are kept until
  it ends (or reaches ``max_track_views``) and become one
  ``SmartProjectionPoseFactorCal3_S2`` (landmark eliminated), so camera-only
  features still constrain rotation and the direction of travel.
"""

from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np
from gtsam.symbol_shorthand import L, X
from hybridnav.datasets.sensors import CameraConfig
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.factors import hybrid_factor, hybrid_noise
from hybridnav.stages.fuse.graph import FusionGraph
from hybridnav.stages.fuse.laserline import LaserLine, ranges_at
from hybridnav.stages.fuse.tracks import Track, undistort


def _robust(base: gtsam.noiseModel.Base, k: float) -> gtsam.noiseModel.Base:
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(k), base)


class VisualFactors:
    """Turns the tracks seen at each keyframe into factors, and keeps their counts."""

    def __init__(
        self, camera: CameraConfig, T_B_C: np.ndarray, range_sigma_m: float, config: FuseConfig
    ) -> None:
        fx, fy, cx, cy = camera.intrinsics
        self.camera = camera
        self.K = gtsam.Cal3_S2(fx, fy, 0.0, cx, cy)
        self.K_inv = np.linalg.inv(camera.K)
        self.T_B_C = T_B_C
        self.body_P_sensor = gtsam.Pose3(T_B_C)
        self.config = config
        hy = config.hybrid
        self.pixel_sigma = hy.bearing_sigma_px
        self.bearing_sigma = hy.bearing_sigma_px / fx
        self.range_sigma = hy.range_sigma_m or range_sigma_m * hy.range_sigma_scale
        self.projection_noise = _robust(
            gtsam.noiseModel.Isotropic.Sigma(2, hy.bearing_sigma_px), hy.huber_k
        )
        self.smart_noise = gtsam.noiseModel.Isotropic.Sigma(2, hy.bearing_sigma_px)
        self.min_baseline = config.frontend.min_smart_baseline_m
        self.smart_params = gtsam.SmartProjectionParams()
        self.smart_params.setDegeneracyMode(gtsam.DegeneracyMode.ZERO_ON_DEGENERACY)
        self.smart_params.setLandmarkDistanceThreshold(200.0)
        self.smart_params.setDynamicOutlierRejectionThreshold(hy.smart_outlier_px)
        self.next_landmark = 0
        self.hybrid_per_keyframe: list[int] = []
        self.centres: dict[int, np.ndarray] = {}
        """Predicted camera centre of every keyframe (for the smart factors' baseline)."""
        self.now_ns = 0
        """Time of the keyframe being processed: a landmark seen now must stay in a
        fixed-lag window at least until then."""

    def use_factorization(self, factorization: str) -> None:
        """Smart factors linearise to Hessian blocks (fast) under CHOLESKY, to Jacobians
        under QR (GTSAM's QR cannot take their Hessian blocks: indeterminate systems)."""
        mode = gtsam.LinearizationMode.HESSIAN
        if factorization == "QR":
            mode = gtsam.LinearizationMode.JACOBIAN_SVD
        self.smart_params.setLinearizationMode(mode)

    def bearing(self, uv_undistorted: np.ndarray) -> np.ndarray:
        """Unit bearing in the camera frame of an undistorted pixel."""
        b = self.K_inv @ np.array([uv_undistorted[0], uv_undistorted[1], 1.0])
        return b / np.linalg.norm(b)

    def keyframe(
        self,
        k: int,
        t_ns: int,
        seen: list[Track],
        ended: list[Track],
        line: LaserLine | None,
        T_W_B: gtsam.Pose3,
        graph: FusionGraph,
        landmark_at: Callable[[int], np.ndarray | None] = lambda _: None,
    ) -> None:
        """Factors of the tracks seen at keyframe k (predicted pose ``T_W_B``).

        ``landmark_at(j)`` gives the current estimate of ``L(j)`` (or None), against
        which a new range is gated.
        """
        switches = self.config.factors
        self.centres[k] = T_W_B.transformFrom(self.body_P_sensor.translation())
        self.now_ns = t_ns
        uv = np.array([t.uv for t in seen]).reshape(-1, 2)
        undist = undistort(uv, self.camera)
        points = np.full((len(seen), 3), np.nan)
        extra = np.zeros(len(seen))
        if line is not None and switches.hybrid:
            hy = self.config.hybrid
            points, extra = ranges_at(
                line, uv, hy.line_tolerance_px, hy.max_range_jump_m, self.pixel_sigma
            )
        hybrid_count = 0
        for track, u, p_C, dr in zip(seen, undist, points, extra, strict=True):
            if np.all(np.isfinite(p_C)) and not self._gated(track, p_C, T_W_B, landmark_at, graph):
                self._hybrid(k, t_ns, track, u, p_C, float(dr), T_W_B, graph)
                hybrid_count += 1
            elif track.landmark is not None:
                self._projection(k, track.landmark, u, graph)
            else:
                track.views.append((k, u))
                if len(track.views) >= self.config.frontend.max_track_views:
                    self._smart(track, graph)
        for track in ended:
            if track.landmark is None:
                self._smart(track, graph)
        self.hybrid_per_keyframe.append(hybrid_count)

    def _gated(
        self,
        track: Track,
        p_C: np.ndarray,
        T_W_B: gtsam.Pose3,
        landmark_at: Callable[[int], np.ndarray | None],
        graph: FusionGraph,
    ) -> bool:
        """True (and counted) when the laser range contradicts the landmark's estimate."""
        if track.landmark is None:
            return False
        p_W = landmark_at(track.landmark)
        if p_W is None:
            return False
        predicted = self.body_P_sensor.transformTo(T_W_B.transformTo(p_W))
        if abs(np.linalg.norm(predicted) - np.linalg.norm(p_C)) <= self.config.hybrid.gate_m:
            return False
        graph.skip("hybrid", "range contradicts its landmark (scan-image time offset?)")
        return True

    def _hybrid(
        self,
        k: int,
        t_ns: int,
        track: Track,
        u: np.ndarray,
        p_C: np.ndarray,
        interp_sigma: float,
        T_W_B: gtsam.Pose3,
        graph: FusionGraph,
    ) -> None:
        bearing = self.bearing(u)
        rho = float(np.linalg.norm(p_C))
        if track.landmark is None:
            track.landmark = self.next_landmark
            self.next_landmark += 1
            p_W = T_W_B.transformFrom(self.body_P_sensor.transformFrom(bearing * rho))
            graph.insert_point(L(track.landmark), p_W, t_ns)
            for k_old, u_old in track.views:
                self._projection(k_old, track.landmark, u_old, graph)
            track.views = []
        else:
            graph.touch(L(track.landmark), t_ns)
        sigma = float(np.hypot(self.range_sigma, interp_sigma))
        noise = hybrid_noise(self.bearing_sigma, sigma, self.config.hybrid.huber_k)
        graph.add("hybrid", hybrid_factor(X(k), L(track.landmark), self.T_B_C, bearing, rho, noise))

    def _projection(self, k: int, landmark: int, u: np.ndarray, graph: FusionGraph) -> None:
        if not self.config.factors.bearing:
            graph.skip("bearing", "switched off")
            return
        graph.touch(L(landmark), self.now_ns)
        factor = gtsam.GenericProjectionFactorCal3_S2(
            np.asarray(u, dtype=float),
            self.projection_noise,
            X(k),
            L(landmark),
            self.K,
            self.body_P_sensor,
        )
        graph.add("bearing", factor)

    def _smart(self, track: Track, graph: FusionGraph) -> None:
        views, track.views = track.views, []
        if len(views) < self.config.frontend.min_track_views:
            return
        if not self.config.factors.bearing:
            graph.skip("smart", "switched off")
            return
        centres = np.array([self.centres[k] for k, _ in views])
        if np.linalg.norm(centres.max(axis=0) - centres.min(axis=0)) < self.min_baseline:
            # At a stop: no parallax, and a nearly degenerate smart factor makes the
            # linear system ill-conditioned (CHOLESKY then gives up).
            graph.skip("smart", "camera baseline too short (vehicle stopped)")
            return
        factor = gtsam.SmartProjectionPoseFactorCal3_S2(
            self.smart_noise, self.K, self.body_P_sensor, self.smart_params
        )
        for k, u in views:
            factor.add(np.asarray(u, dtype=float), X(k))
        graph.add("smart", factor)

"""One incremental pass over a session: the keyframe schedule, IMU factors, GNSS, updates.

The state of the pass lives in one object so that ``estimator.fuse`` reads as
its steps.  It keeps the newest estimate of every keyframe (for the front
end's predictions) and, with a fixed-lag smoother, each keyframe's estimate
and covariance as it leaves the window, for the backward pass that smooths them
once the session is over.
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X
from hybridnav.stages.fuse.backward import BackwardPass, state_keys
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.graph import FusionGraph
from hybridnav.stages.fuse.imu import ImuTimeline, preintegration_params
from hybridnav.stages.fuse.initialise import session_start
from hybridnav.stages.fuse.interface import Frontend, FusionInputs
from hybridnav.stages.fuse.keyframes import attach_fixes, keyframe_times, used_fixes
from hybridnav.stages.fuse.motion import MotionModel
from hybridnav.stages.fuse.solver import IncrementalSolver, solve_error


def _gnss_noise(sigma: float, huber_k: float | None) -> gtsam.noiseModel.Base:
    base = gtsam.noiseModel.Isotropic.Sigma(3, sigma)
    if huber_k is None:
        return base
    return gtsam.noiseModel.Robust.Create(gtsam.noiseModel.mEstimator.Huber.Create(huber_k), base)


class KeyframePass:
    """State of one incremental pass (kept in one object so ``fuse`` reads as its steps)."""

    def __init__(self, inputs: FusionInputs, config: FuseConfig, frontend: Frontend | None):
        self.inputs, self.config, self.frontend = inputs, config, frontend
        self.timeline = ImuTimeline(inputs.imu)
        self.notes: list[str] = []
        self.use_imu = config.factors.imu
        self.params = preintegration_params(inputs.imu_config, inputs.gravity, config.imu)
        self.gap_params = preintegration_params(
            inputs.imu_config, inputs.gravity, config.imu, config.imu.gap_noise_scale
        )
        keep_full = config.solver.method != "isam2"
        self.graph = FusionGraph(keep_full=keep_full)
        self.solver: IncrementalSolver
        self.factorization = "QR"
        self.motion = MotionModel(self.timeline, self.params)
        self.states: dict[int, tuple[gtsam.Pose3, np.ndarray, gtsam.imuBias.ConstantBias]] = {}
        self.covariances: dict[int, np.ndarray] = {}
        self.window_start = 0
        """First keyframe still inside a fixed-lag smoother's window."""
        self.backward = BackwardPass(self.use_imu)

    def schedule(self) -> tuple[np.ndarray, dict[int, list[int]], np.ndarray | None, int]:
        """Keyframe times, fixes per keyframe, the used-fix mask and the session start."""
        cfg = self.config
        t_start, note = session_start(self.timeline, cfg.imu.max_gap_s, cfg.init.window_s)
        if note:
            self.notes.append(note)
        gnss = self.inputs.gnss if cfg.factors.gnss else None
        if self.inputs.gnss is not None and not cfg.factors.gnss:
            self.graph.skip("gnss", "switched off", len(self.inputs.gnss))
        anchors = self.frontend.anchor_times() if self.frontend is not None else None
        if anchors is None and self.inputs.gnss is not None:
            anchors = self.inputs.gnss.t_ns
        t0 = t_start
        mask = None
        if gnss is not None and len(gnss):
            mask = used_fixes(gnss, cfg.gnss, t_start) & (gnss.t_ns >= t_start)
            if mask.any():
                t0 = int(gnss.t_ns[np.flatnonzero(mask)[0]])
        if anchors is not None:
            later = anchors[anchors >= t0]
            if later.size:
                t0 = int(later[0])
        t_end = self.timeline.end_ns
        if cfg.max_duration_s is not None:
            t_end = min(t_end, t0 + round(cfg.max_duration_s * 1e9))
        times = keyframe_times(t0, t_end, cfg.keyframe_interval_s, anchors)
        per_kf: dict[int, list[int]] = {}
        if mask is not None and gnss is not None:
            fix_idx = np.flatnonzero(mask & (gnss.t_ns <= t_end))
            times, mapping = attach_fixes(times, gnss.t_ns[fix_idx], cfg.gnss.time_tolerance_s)
            for f, k in mapping.items():
                per_kf.setdefault(k, []).append(int(fix_idx[f]))
        return times, per_kf, mask, t0

    def add_gnss(self, k: int, fixes: list[int]) -> None:
        gnss = self.inputs.gnss
        assert gnss is not None
        sigma = gnss.sigma_m if gnss.sigma_m is not None else self.config.gnss.sigma_m
        noise = _gnss_noise(sigma, self.config.gnss.huber_k)
        for f in fixes:
            self.graph.add("gnss", gtsam.GPSFactor(X(k), gnss.p_W[f], noise))

    def predict(self, k: int, t_ns: int) -> tuple[gtsam.Pose3, np.ndarray | None, object]:
        """Initial guess of keyframe k and, with the IMU, its preintegrated factor."""
        t_prev = self.graph.keyframe_t_ns[k - 1]
        pose_prev, vel_prev, bias_prev = self.states[k - 1]
        if not self.use_imu:
            return self.motion.pose_at(t_ns), None, None
        span = self.timeline.span(t_prev, t_ns)
        params = self.params
        if span.longest_s > self.config.imu.max_gap_s:
            params = self.gap_params
            self.graph.degrade("imu", "IMU gap bridged with inflated noise")
            self.notes.append(
                f"IMU gap of {span.longest_s:.3f} s before keyframe {k} "
                f"(t = {t_ns * 1e-9:.3f} s): bridged, noise x{self.config.imu.gap_noise_scale:g}"
            )
        pim = gtsam.PreintegratedCombinedMeasurements(params, bias_prev)
        self.timeline.integrate(pim, span)
        state = pim.predict(
            gtsam.NavState(pose_prev.rotation(), pose_prev.translation(), vel_prev), bias_prev
        )
        factor = gtsam.CombinedImuFactor(X(k - 1), V(k - 1), X(k), V(k), B(k - 1), B(k), pim)
        return state.pose(), state.velocity(), factor

    def _refresh(self, k: int) -> None:
        """Read back the newest estimate of keyframe k into the motion model."""
        pose = self.solver.pose(X(k))
        vel = self.solver.vector(V(k)) if self.use_imu else np.zeros(3)
        bias = self.solver.bias(B(k)) if self.use_imu else gtsam.imuBias.ConstantBias()
        self.states[k] = (pose, vel, bias)
        self.motion.reset(
            self.graph.keyframe_t_ns[k],
            pose,
            vel if self.use_imu else None,
            bias if self.use_imu else None,
        )

    def update_due(self, k: int, times: np.ndarray) -> bool:
        """Update after keyframe k every ``update_every`` keyframes, at the last one, and
        before a gap in the data longer than a fixed lag: the next update would let k go,
        and the smoother must have held it to give its estimate and covariance."""
        if k % self.config.solver.update_every == 0 or k == times.size - 1:
            return True
        lag = self.config.solver.fixed_lag_s
        return self.solver.fixed_lag and lag is not None and (times[k + 1] - times[k]) * 1e-9 >= lag

    def update(self, k: int) -> None:
        """Add the new factors and read back keyframe k's estimate.  GTSAM may give up in
        any of the steps (an update can succeed and the back-substitution after it fail),
        so all of them are one solve that fails with the stage's error."""
        factors, values, stamps = self.graph.pop_new()
        try:
            if self.solver.fixed_lag:
                self._marginals_before_leaving(stamps)
            self.solver.update(factors, values, stamps)
            if self.solver.fixed_lag:
                self._keep_window_estimates()
            self._refresh(k)
        except RuntimeError as exc:
            raise solve_error(exc, self.graph.keyframe_t_ns) from exc

    def _marginals_before_leaving(self, stamps: dict[int, float]) -> None:
        """A fixed-lag smoother forgets old keyframes: take their covariance first."""
        if not stamps:
            return
        self.marginals_older_than(max(stamps.values()) - float(self.config.solver.fixed_lag_s or 0))

    def marginals_older_than(self, horizon: float) -> None:
        """Let the keyframes older than ``horizon`` (s) leave the window (which then starts
        after them), each with what the backward pass needs."""
        times = self.graph.keyframe_t_ns
        while self.window_start < len(times) and times[self.window_start] * 1e-9 < horizon:
            k = self.window_start
            keys = state_keys(k, self.use_imu)
            if self.solver.holds(X(k + 1)):
                joint = self.solver.joint_marginal(keys + state_keys(k + 1, self.use_imu))
                P = self.backward.depart(k, self.states[k], self.states[k + 1], joint)
            else:
                P = self.backward.depart(k, self.states[k], None, self.solver.joint_marginal(keys))
            self.covariances[k] = P[:6, :6]
            self.window_start += 1

    def smooth_departed(self) -> None:
        """After the last update: the final window's estimates and covariances as they are,
        and the keyframes that left before it smoothed back from them."""
        n, first = self.graph.n_keyframes, self.window_start
        if self.config.solver.covariances:
            for k in range(first, n):
                self.covariances[k] = self.solver.marginal(X(k))
        if first == 0:
            return
        kept = self.solver.joint_marginal(state_keys(first, self.use_imu))
        states, covs = self.backward.smooth([self.states[k] for k in range(first + 1)], first, kept)
        for k in range(first):
            self.states[k], self.covariances[k] = states[k], covs[k][:6, :6]

    def _keep_window_estimates(self) -> None:
        values = self.solver.estimate()
        for i in range(self.window_start, self.graph.n_keyframes):
            if values.exists(X(i)):
                vel = values.atVector(V(i)) if self.use_imu else np.zeros(3)
                bias = values.atConstantBias(B(i)) if self.use_imu else gtsam.imuBias.ConstantBias()
                self.states[i] = (values.atPose3(X(i)), vel, bias)

"""Whether a fused trajectory can be trusted, judged without ground truth.

A solution that diverged still writes files; what tells it apart is that its
own inputs disagree with it.  Each check reads what the estimator and front
end already have (decision 21, ``docs/fusion-initialisation.md``):

* **scan matching refused**: the share of scan matches ICP or the prediction
  gate refused.  A healthy run refuses a few; a run whose predictions are
  wrong (a diverged velocity, swapped IMU axes) refuses nearly all.
* **laser vs solution**: the accepted matches' planar motion against the
  solved relative poses, as a share of the step (a wrong ``T_CL`` turns the
  laser's motion against the body's).
* **IMU vs solution** (issue 26 item 4): over windows of ``window_s`` the IMU
  is integrated from the solved state at the window's start (its solved bias)
  and compared with the solved state at the end, whitened by the
  preintegration's own covariance (rotation, position, velocity: χ² with 9
  degrees of freedom).  A solution that moved where the IMU says it cannot
  have — worse than the IMU alone — shows up here.
* **hybrid ranges refused**: the share refused against the landmark's
  prediction (a wrong extrinsic, a time offset, or a diverged pose).
* **divergence**: non-finite states or a speed no vehicle reaches: nothing
  usable (``FusionError``, exit code 4).

The verdict is ``ok`` or ``degraded`` with one reason per failed check.  The
time-offset diagnostic of ``diagnostics.py`` is only offered when the trajectory
agrees with the IMU (``trajectory_trusted``): a diverged estimator makes every
sensor look late, while a late laser alone leaves the IMU-consistent trajectory
intact and is then the laser's fault, rightly named.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
from hybridnav.stages.fuse.config import TrustSettings
from hybridnav.stages.fuse.imu import ImuTimeline
from hybridnav.stages.fuse.interface import FusionResult
from hybridnav.stages.fuse.scanmatch import KeyframeMatch
from scipy.stats import chi2

MIN_ATTEMPTS = 10
"""A refusal share is judged only over at least this many attempts."""


@dataclass(frozen=True)
class TrustVerdict:
    """The outcome of the checks: ``ok``, ``degraded`` (reasons) or ``failed`` (nothing usable)."""

    status: str
    reasons: list[str] = field(default_factory=list)
    signals: dict = field(default_factory=dict)
    """Every figure a check computed, for ``fuse_metrics.json``."""
    trajectory_trusted: bool = True
    """The trajectory agrees with the IMU (the only sensor no check here can blame): then a
    laser's disagreement may be the laser's fault, and the clock diagnostic is offered."""

    def as_dict(self) -> dict:
        return {
            "status": self.status,
            "reasons": list(self.reasons),
            "trajectory_trusted": self.trajectory_trusted,
            "signals": self.signals,
        }


def _share(counts: dict, kind: str, ignore: tuple[str, ...] = ()) -> tuple[float, int]:
    """Share of ``kind`` factors refused (reasons in ``ignore`` are not attempts)."""
    skipped = sum(
        n
        for reason, n in counts["skip_reasons"].items()
        if reason.startswith(f"{kind}:") and not any(word in reason for word in ignore)
    )
    attempts = skipped + int(counts["added"].get(kind, 0))
    return (skipped / attempts if attempts else 0.0), attempts


def laser_disagreement(
    matches: list[KeyframeMatch], poses: np.ndarray, T_B_L: np.ndarray
) -> tuple[float, float] | None:
    """Median planar residual of the accepted matches against the solved relative poses (m)
    and the median planar step they measured (m); None without matches."""
    if not matches:
        return None
    residual, step = [], []
    for match in matches:
        D = match.residual_L(poses, T_B_L)
        residual.append(float(np.hypot(D[0, 3], D[1, 3])))
        step.append(float(np.hypot(match.T_L[0, 3], match.T_L[1, 3])))
    return float(np.median(residual)), float(np.median(step))


def imu_window_chi2(
    result: FusionResult,
    timeline: ImuTimeline,
    params: gtsam.PreintegrationCombinedParams,
    window_s: float,
) -> np.ndarray:
    """χ² (9 dof) of the solved state at the end of each window against the IMU's prediction
    from the solved state at its start (non-overlapping windows, keyframe to keyframe)."""
    t = result.keyframe_t_ns
    out, i = [], 0
    while True:
        j = int(np.searchsorted(t, t[i] + round(window_s * 1e9)))
        if j >= t.size:
            break
        bias = gtsam.imuBias.ConstantBias(result.biases[i, :3], result.biases[i, 3:])
        pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
        timeline.integrate(pim, timeline.span(int(t[i]), int(t[j])))
        start = gtsam.NavState(gtsam.Pose3(result.poses[i]), result.velocities[i])
        predicted = pim.predict(start, bias)
        solved = gtsam.NavState(gtsam.Pose3(result.poses[j]), result.velocities[j])
        # NavState tangent: rotation, position, velocity (body frame), as preintMeasCov orders.
        d = predicted.localCoordinates(solved)
        cov = np.asarray(pim.preintMeasCov())[:9, :9]
        out.append(float(d @ np.linalg.solve(cov, d)))
        i = j
    return np.asarray(out)


def assess(
    result: FusionResult,
    timeline: ImuTimeline,
    params: gtsam.PreintegrationCombinedParams,
    matches: list[KeyframeMatch],
    T_B_L: np.ndarray | None,
    settings: TrustSettings,
) -> TrustVerdict:
    """Run every check on a solved session."""
    signals: dict = {"start": result.init.start}
    reasons: list[str] = []
    speeds = np.linalg.norm(result.velocities, axis=1)
    finite = bool(np.isfinite(result.poses).all() and np.isfinite(result.velocities).all())
    signals["max_speed_m_s"] = float(speeds.max()) if finite else None
    if not finite or speeds.max() > settings.max_speed_m_s:
        what = "non-finite states" if not finite else f"a speed of {speeds.max():.0f} m/s"
        return TrustVerdict("failed", [f"the solution diverged ({what})"], signals, False)
    refused, attempts = _share(result.counts, "scan_matching", ("no scan", "has no scan"))
    signals["scan_matching_refused_share"] = round(refused, 4)
    signals["scan_matching_attempts"] = attempts
    if attempts >= MIN_ATTEMPTS and refused > settings.max_scan_refused_share:
        reasons.append(
            f"{refused:.0%} of {attempts} scan matches refused (the laser contradicts the "
            "motion the estimate predicts)"
        )
    hybrid_refused, hybrid_attempts = _share(result.counts, "hybrid", ("no scan",))
    signals["hybrid_refused_share"] = round(hybrid_refused, 4)
    if hybrid_attempts >= MIN_ATTEMPTS and hybrid_refused > settings.max_hybrid_refused_share:
        reasons.append(
            f"{hybrid_refused:.0%} of {hybrid_attempts} hybrid ranges refused against their "
            "landmarks"
        )
    if T_B_L is not None:
        laser = laser_disagreement(matches, result.poses, T_B_L)
        if laser is not None:
            residual, step = laser
            signals["laser_residual_median_m"] = round(residual, 5)
            signals["laser_step_median_m"] = round(step, 4)
            limit = max(settings.laser_residual_floor_m, settings.laser_residual_share * step)
            if residual > limit:
                reasons.append(
                    f"scan matches disagree with the solution by {residual * 100:.1f} cm per "
                    f"{step:.2f} m step (a wrong T_CL or laser placement?)"
                )
    chi = imu_window_chi2(result, timeline, params, settings.window_s)
    imu_agrees = True
    if chi.size:
        bound = float(chi2.ppf(0.99, 9))
        median = float(np.median(chi))
        signals["imu_window_chi2_median"] = round(median, 3)
        signals["imu_window_share_over_99"] = round(float(np.mean(chi > bound)), 4)
        signals["imu_windows"] = int(chi.size)
        imu_agrees = median <= settings.imu_chi2_factor * bound
        if not imu_agrees:
            reasons.append(
                f"the solution departs from the IMU's prediction over {settings.window_s:g} s "
                f"windows (median χ² {median:.0f}, 99 % bound {bound:.1f}): fused motion the "
                "IMU says is impossible"
            )
    return TrustVerdict("degraded" if reasons else "ok", reasons, signals, imu_agrees)

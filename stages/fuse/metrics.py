"""Trajectory metrics of SPEC section 7: the one home of ATE, RPE, drift and NEES.

The fuse stage (on the files it writes), the report and ``hybridnav eval`` all
compute their figures here, from TUM files read by evo's own reader, so one
trajectory has one ATE and one RPE wherever it is shown
(docs/decisions/ for why these definitions):

* association: the truth interpolated at the estimate's times (evo's interpolation
  sync, ``evo_ape ... --sync_method interpolation``), so a keyframe between two
  truth samples is not judged against the nearer one;
* ATE: RMSE of the position error after SE(3) Umeyama alignment (``ate_se3``), and
  without alignment (``ate_unaligned``) — where "without" still means in the truth's
  frame: when no GNSS fixes the world frame, it is the initial heading and position
  (the gauge), so the estimate is moved by the first pose's yaw and position
  difference only (roll and pitch are observable from gravity);
* rotation error in that same frame (``rotation_deg``): after an SE(3) alignment a
  short straight drive leaves the rotation about its own line undetermined;
* RPE of the translation over 1 m / 10 m / 100 m of travelled distance (``rpe_m``,
  keyed by the length; evo, 10 % tolerance, consecutive pairs);
* drift: the final position error (in the gauge frame) as % of the distance;
* NEES of every keyframe with a marginal covariance: ξ with ``T_gt = T_est·Exp(ξ)``
  (GTSAM's chart in the estimate's body frame, rotation then translation: the
  tangent of the marginals), against the χ²(6) 95 % bounds.
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import gtsam
import numpy as np
import pandas as pd
from evo.core import filters, metrics, sync
from evo.core.geometry import GeometryException
from evo.core.sync_method import SyncMethod
from evo.core.trajectory import PoseTrajectory3D
from evo.core.units import Unit
from evo.tools import file_interface
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.geometry import R_to_quat_wxyz, make_T, so3_exp
from scipy.stats import chi2

RPE_DELTAS_M = (1.0, 10.0, 100.0)
RPE_DELTA_TOLERANCE = 0.1
"""evo's default relative tolerance on a segment's length."""
NEES_DOF = 6
SYNC_MAX_DIFF_S = 0.01
"""evo's default association window (the estimate must lie within the truth's span)."""
COV_MATCH_S = 1e-3
"""A covariance row belongs to the keyframe within this time."""


def to_evo(t_ns: np.ndarray, poses: np.ndarray, name: str) -> PoseTrajectory3D:
    """An evo trajectory from int-ns times and (N, 4, 4) ``T_W_B``."""
    return PoseTrajectory3D(
        positions_xyz=poses[:, :3, 3],
        orientations_quat_wxyz=R_to_quat_wxyz(poses[:, :3, :3]),
        timestamps=np.asarray(t_ns, dtype=np.int64) * 1e-9,
        name=name,
    )


def read_tum(path: Path) -> PoseTrajectory3D:
    """A TUM file read by evo's own reader; a truncated or edited file is bad input."""
    try:
        return file_interface.read_tum_trajectory_file(str(path))
    except file_interface.FileInterfaceException as exc:
        raise DatasetError(path, f"not a readable TUM trajectory ({exc})") from exc


def _yaw(R: np.ndarray) -> float:
    return math.atan2(R[1, 0], R[0, 0])


def gauge_alignment(T_gt0: np.ndarray, T_est0: np.ndarray) -> np.ndarray:
    """Transform of the estimate's world that matches the first pose's yaw and position."""
    R = so3_exp(np.array([0.0, 0.0, _yaw(T_gt0[:3, :3]) - _yaw(T_est0[:3, :3])]))
    return make_T(R, T_gt0[:3, 3] - R @ T_est0[:3, 3])


def associate(
    gt: PoseTrajectory3D, est: PoseTrajectory3D
) -> tuple[PoseTrajectory3D, PoseTrajectory3D]:
    """Truth interpolated at the estimate's times (evo's interpolation sync)."""
    return sync.associate_trajectories(
        gt, est, sync_method=SyncMethod.interpolation, max_diff=SYNC_MAX_DIFF_S
    )


def _stats(values: np.ndarray) -> dict[str, float]:
    return {
        "rmse": float(np.sqrt(np.mean(values**2))),
        "mean": float(np.mean(values)),
        "median": float(np.median(values)),
        "max": float(np.max(values)),
    }


def _rpe(ref: PoseTrajectory3D, est: PoseTrajectory3D, delta_m: float) -> dict[str, Any] | None:
    """evo's RPE (translation part) over segments of ``delta_m`` metres; None if too short."""
    rpe = metrics.RPE(
        metrics.PoseRelation.translation_part,
        delta=delta_m,
        delta_unit=Unit.meters,
        rel_delta_tol=RPE_DELTA_TOLERANCE,
        all_pairs=False,
    )
    try:
        rpe.process_data((ref, est))
    except (metrics.MetricsException, filters.FilterException):
        return None
    if len(rpe.error) == 0:
        return None
    out: dict[str, Any] = {
        k: float(v) for k, v in rpe.get_all_statistics().items() if k in ("rmse", "mean", "max")
    }
    out["pairs"] = len(rpe.error)
    out["rmse_percent"] = 100.0 * out["rmse"] / delta_m
    return out


@dataclass(frozen=True)
class TrajectoryErrors:
    """Accuracy of one estimated trajectory against the truth: per pose, and summarised."""

    name: str
    t_s: np.ndarray
    """Times of the associated poses (seconds, as in the TUM files)."""
    ape_aligned_m: np.ndarray
    """Position error of every pose after SE(3) alignment."""
    ape_unaligned_m: np.ndarray
    """Position error of every pose in the truth's frame (gauge-aligned, see above)."""
    rotation_deg: np.ndarray
    """Rotation error of every pose in the truth's frame."""
    summary: dict[str, Any]


def evaluate(
    name: str,
    gt: PoseTrajectory3D,
    est: PoseTrajectory3D,
    gauge: bool,
    segments_m: tuple[float, ...] = RPE_DELTAS_M,
) -> TrajectoryErrors | None:
    """ATE (aligned and not), rotation error, RPE per segment, drift and final error.

    Args:
        gauge: the estimate's world is not the truth's (no GNSS, no known start): move it
            by the first pose's yaw and position difference for the unaligned figures.

    Returns ``None`` when fewer than three poses associate with the truth.
    """
    try:
        ref, est = associate(gt, est)
    except sync.SyncException:
        return None
    if ref.num_poses < 3:
        return None
    T_gt = np.asarray(ref.poses_se3)
    T_est = np.asarray(est.poses_se3)
    if gauge:
        T_est = gauge_alignment(T_gt[0], T_est[0]) @ T_est
    unaligned = np.linalg.norm(T_est[:, :3, 3] - T_gt[:, :3, 3], axis=1)
    R_err = np.einsum("nji,njk->nik", T_est[:, :3, :3], T_gt[:, :3, :3])
    cos = np.clip((np.trace(R_err, axis1=1, axis2=2) - 1.0) / 2.0, -1.0, 1.0)
    rotation = np.degrees(np.arccos(cos))
    aligned_est = copy.deepcopy(est)
    try:
        aligned_est.align(ref, correct_scale=False)
        aligned = np.linalg.norm(aligned_est.positions_xyz - ref.positions_xyz, axis=1)
    except GeometryException:
        # Collinear positions: Umeyama has no unique rotation; the gauge frame stands in.
        aligned = unaligned
    length = float(ref.path_length)
    summary: dict[str, Any] = {
        "poses": int(ref.num_poses),
        "duration_s": float(ref.timestamps[-1] - ref.timestamps[0]),
        "distance_m": length,
        "ate_se3": _stats(aligned),
        "ate_se3_percent": 100.0 * _stats(aligned)["rmse"] / length if length > 0 else None,
        "ate_unaligned": _stats(unaligned),
        "rotation_deg": _stats(rotation),
        "rpe_m": {f"{d:g}": _rpe(ref, est, d) for d in segments_m},
        "final_error_m": float(unaligned[-1]),
        "drift_percent": 100.0 * float(unaligned[-1]) / length if length > 0 else None,
    }
    return TrajectoryErrors(name, np.asarray(ref.timestamps), aligned, unaligned, rotation, summary)


@dataclass(frozen=True)
class Consistency:
    """Errors of the fused keyframes against their marginal covariances."""

    t_s: np.ndarray
    error_B: np.ndarray
    """(N, 3) position error (truth − estimate) in the estimated body frame, m."""
    sigma_B: np.ndarray
    """(N, 3) one-sigma position uncertainty along the body axes, m."""
    nees: np.ndarray
    """(N,) 6-DoF pose NEES."""
    nees_position: np.ndarray
    """(N,) 3-DoF position NEES."""
    summary: dict[str, Any]


def read_covariances(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """``trajectory_fused_cov.csv``: int ns times and (N, 6, 6) covariances."""
    table = pd.read_csv(path, header=None, comment="#", dtype=float)
    t_ns = table.iloc[:, 0].to_numpy().astype(np.int64)
    cov = table.iloc[:, 1:37].to_numpy(float).reshape(-1, 6, 6)
    return t_ns, cov


def consistency(
    gt: PoseTrajectory3D, fused: PoseTrajectory3D, cov_csv: Path, gauge: bool
) -> Consistency | None:
    """NEES and the 3σ position envelope of the fused keyframes (None if nothing matches)."""
    t_cov_ns, cov = read_covariances(cov_csv)
    try:
        ref, est = associate(gt, fused)
    except sync.SyncException:
        return None
    if ref.num_poses == 0 or t_cov_ns.size == 0:
        return None
    T_gt = np.asarray(ref.poses_se3)
    T_est = np.asarray(est.poses_se3)
    if gauge:
        T_est = gauge_alignment(T_gt[0], T_est[0]) @ T_est
    t_est = np.asarray(est.timestamps)
    t_cov = t_cov_ns * 1e-9
    idx = np.clip(np.searchsorted(t_cov, t_est), 1, max(len(t_cov) - 1, 1))
    idx = np.where(np.abs(t_cov[idx - 1] - t_est) <= np.abs(t_cov[idx] - t_est), idx - 1, idx)
    idx = np.minimum(idx, len(t_cov) - 1)
    rows = []
    for k in np.flatnonzero(np.abs(t_cov[idx] - t_est) <= COV_MATCH_S):
        P = cov[idx[k]]
        if not np.all(np.isfinite(P)):
            continue
        xi = np.asarray(gtsam.Pose3(T_est[k]).localCoordinates(gtsam.Pose3(T_gt[k])))
        try:
            n6 = float(xi @ np.linalg.solve(P, xi))
            n3 = float(xi[3:] @ np.linalg.solve(P[3:, 3:], xi[3:]))
        except np.linalg.LinAlgError:
            continue
        rows.append((t_est[k], xi[3:], np.sqrt(np.diag(P)[3:]), n6, n3))
    if not rows:
        return None
    t, e, s, n6, n3 = (np.array(c) for c in zip(*rows, strict=True))
    lo, hi = chi2.ppf([0.025, 0.975], NEES_DOF)
    bound = float(chi2.ppf(0.95, NEES_DOF))
    bound3 = float(chi2.ppf(0.95, 3))
    summary = {
        "evaluated": len(t),
        "mean": float(np.mean(n6)),
        "median": float(np.median(n6)),
        "bound_95": bound,
        "fraction_inside_95": float(np.mean(n6 <= bound)),
        "two_sided_95": [float(lo), float(hi)],
        "fraction_in_two_sided_95": float(np.mean((n6 >= lo) & (n6 <= hi))),
        "position_mean": float(np.mean(n3)),
        "position_bound_95": bound3,
        "position_fraction_inside_95": float(np.mean(n3 <= bound3)),
        "fraction_within_3sigma": float(np.mean(np.all(np.abs(e) <= 3 * s, axis=1))),
    }
    return Consistency(t, e, s, n6, n3, summary)


def positions_at(t_ns: np.ndarray, poses: np.ndarray, query_ns: np.ndarray) -> np.ndarray:
    """Positions of a (dense) trajectory linearly interpolated at ``query_ns`` (inside it)."""
    t = (t_ns - t_ns[0]) * 1e-9
    q = (query_ns - t_ns[0]) * 1e-9
    return np.column_stack([np.interp(q, t, poses[:, i, 3]) for i in range(3)])


def gnss_metrics(
    t_ns: np.ndarray,
    poses: np.ndarray,
    fixes_t_ns: np.ndarray,
    fixes_p_W: np.ndarray,
    used: np.ndarray,
    outages_s: tuple[tuple[float, float], ...],
    t0_ns: int,
) -> dict:
    """Position error at the GNSS fixes: used ones (fit) and unused ones (evaluation).

    Fixes outside the fused time span are left out.  For each outage window the
    error at the fixes inside it is the drift of the IMU (and any other sensor)
    without GNSS.
    """
    inside = (fixes_t_ns >= t_ns[0]) & (fixes_t_ns <= t_ns[-1])
    err = np.full(fixes_t_ns.shape, np.nan)
    p = positions_at(t_ns, poses, fixes_t_ns[inside])
    err[inside] = np.linalg.norm(p - fixes_p_W[inside], axis=1)

    def rmse(mask: np.ndarray) -> float | None:
        e = err[mask & inside]
        return float(np.sqrt(np.mean(e**2))) if e.size else None

    out: dict = {
        "fixes": int(inside.sum()),
        "used": int((used & inside).sum()),
        "rmse_used_m": rmse(used),
        "rmse_unused_m": rmse(~used),
        "max_unused_m": float(np.nanmax(err[~used & inside])) if (~used & inside).any() else None,
        "outages": [],
    }
    t_rel = (fixes_t_ns - t0_ns) * 1e-9
    for start, end in outages_s:
        m = inside & (t_rel >= start) & (t_rel <= end)
        if not m.any():
            continue
        e = err[m]
        out["outages"].append(
            {
                "start_s": float(start),
                "end_s": float(end),
                "fixes": int(m.sum()),
                "max_error_m": float(e.max()),
                "rmse_m": float(np.sqrt(np.mean(e**2))),
                "error_at_end_m": float(e[-1]),
            }
        )
    return out

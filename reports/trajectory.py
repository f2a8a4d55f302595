"""Trajectory accuracy and consistency, computed with evo on the fuse stage's TUM files.

The figures follow SPEC section 7 and are computed the way evo's command-line
tools compute them, so that ``evo_ape tum trajectory_gt.tum trajectory_fused.tum -a``
and ``evo_rpe ... --delta 10 --delta_unit m`` print the same numbers: poses
associated by nearest timestamp within 10 ms, SE(3) Umeyama alignment for the
aligned ATE, RPE of the translation part over consecutive pairs of poses whose
travelled distance is the segment length (10 % tolerance).  NEES uses the
marginal covariances the fuse stage wrote (``trajectory_fused_cov.csv``: GTSAM
Pose3 tangent, rotation then translation, body frame), against the truth
without alignment: the covariance belongs to the fused world frame.
"""

from __future__ import annotations

import copy
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from evo.core import filters, metrics, sync
from evo.core.trajectory import PoseTrajectory3D
from evo.core.units import Unit
from evo.tools import file_interface
from hybridnav.datasets.geometry import invert_T, so3_log
from hybridnav.pipeline.errors import DatasetError
from scipy.stats import chi2

MAX_DIFF_S = 0.01
"""evo's default association window."""
COV_MATCH_S = 1e-3
"""A covariance row belongs to the keyframe pose within this time."""


def read_tum(path: Path) -> PoseTrajectory3D:
    """A TUM file read by evo's own reader; a truncated or edited file is bad input."""
    try:
        return file_interface.read_tum_trajectory_file(str(path))
    except file_interface.FileInterfaceException as exc:
        raise DatasetError(path, f"not a readable TUM trajectory ({exc})") from exc


@dataclass(frozen=True)
class EstimateEval:
    """Accuracy of one estimated trajectory against the truth."""

    name: str
    t_s: np.ndarray
    """Times of the associated poses (seconds, as in the TUM files)."""
    ape_aligned_m: np.ndarray
    """Position error of every pose after SE(3) alignment."""
    ape_unaligned_m: np.ndarray
    summary: dict[str, Any]


def _stats(values: np.ndarray) -> dict[str, float]:
    return {
        "rmse": float(np.sqrt(np.mean(values**2))),
        "mean": float(np.mean(values)),
        "median": float(np.median(values)),
        "max": float(np.max(values)),
    }


def _rpe(ref: PoseTrajectory3D, est: PoseTrajectory3D, delta_m: float) -> dict[str, float] | None:
    """evo's RPE (translation part) over segments of ``delta_m`` metres; None if too short."""
    rpe = metrics.RPE(
        metrics.PoseRelation.translation_part,
        delta=delta_m,
        delta_unit=Unit.meters,
        rel_delta_tol=0.1,
        all_pairs=False,
    )
    try:
        rpe.process_data((ref, est))
    except (metrics.MetricsException, filters.FilterException):
        return None
    if len(rpe.error) == 0:
        return None
    out = {k: float(v) for k, v in rpe.get_all_statistics().items() if k in ("rmse", "mean", "max")}
    out["pairs"] = len(rpe.error)
    out["rmse_pct"] = 100.0 * out["rmse"] / delta_m
    return out


def evaluate(
    name: str, gt: PoseTrajectory3D, est: PoseTrajectory3D, segments_m: tuple[float, ...]
) -> EstimateEval | None:
    """ATE (aligned and not), RPE per segment, drift and final error of ``est``.

    Returns ``None`` when fewer than three poses associate with the truth.
    """
    ref, est = sync.associate_trajectories(gt, est, max_diff=MAX_DIFF_S)
    if ref.num_poses < 3:
        return None
    ape = metrics.APE(metrics.PoseRelation.translation_part)
    ape.process_data((ref, est))
    unaligned = np.asarray(ape.error, float)
    aligned_est = copy.deepcopy(est)
    aligned_est.align(ref, correct_scale=False)
    ape_a = metrics.APE(metrics.PoseRelation.translation_part)
    ape_a.process_data((ref, aligned_est))
    aligned = np.asarray(ape_a.error, float)
    length = float(ref.path_length)
    summary: dict[str, Any] = {
        "poses": int(ref.num_poses),
        "path_length_m": length,
        "duration_s": float(ref.timestamps[-1] - ref.timestamps[0]),
        "ate_aligned_m": _stats(aligned),
        "ate_unaligned_m": _stats(unaligned),
        "ate_aligned_pct": 100.0 * float(np.sqrt(np.mean(aligned**2))) / length if length else None,
        "final_error_m": float(unaligned[-1]),
        "drift_pct": 100.0 * float(unaligned[-1]) / length if length else None,
        "rpe_m": {f"{d:g}": _rpe(ref, est, d) for d in segments_m},
    }
    return EstimateEval(name, np.asarray(ref.timestamps), aligned, unaligned, summary)


@dataclass(frozen=True)
class Consistency:
    """Errors of the fused keyframes against their covariances."""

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


def pose_error_tangent(T_est: np.ndarray, T_gt: np.ndarray) -> np.ndarray:
    """ξ with ``T_gt = T_est · Exp(ξ)`` (rotation then translation), to first order.

    The right perturbation in the body frame is the tangent GTSAM's marginals live in;
    the translation part is ``R_estᵀ (p_gt − p_est)``, exact for the position.
    """
    D = invert_T(T_est) @ T_gt
    return np.concatenate([so3_log(D[:3, :3]), D[:3, 3]])


def consistency(gt: PoseTrajectory3D, fused: PoseTrajectory3D, cov_csv: Path) -> Consistency | None:
    """NEES and the 3σ position envelope of the fused keyframes (None if nothing matches)."""
    t_cov_ns, cov = read_covariances(cov_csv)
    ref, est = sync.associate_trajectories(gt, fused, max_diff=MAX_DIFF_S)
    t_est = np.asarray(est.timestamps)
    t_cov = t_cov_ns * 1e-9
    idx = np.clip(np.searchsorted(t_cov, t_est), 1, max(len(t_cov) - 1, 1))
    idx = np.where(np.abs(t_cov[idx - 1] - t_est) <= np.abs(t_cov[idx] - t_est), idx - 1, idx)
    ok = np.abs(t_cov[idx] - t_est) <= COV_MATCH_S
    if not np.any(ok):
        return None
    rows = []
    for k in np.flatnonzero(ok):
        P = cov[idx[k]]
        xi = pose_error_tangent(est.poses_se3[k], ref.poses_se3[k])
        nees = float(xi @ np.linalg.solve(P, xi))
        nees_p = float(xi[3:] @ np.linalg.solve(P[3:, 3:], xi[3:]))
        rows.append((t_est[k], xi[3:], np.sqrt(np.diag(P)[3:]), nees, nees_p))
    t, e, s, n6, n3 = (np.array(c) for c in zip(*rows, strict=True))
    lo6, hi6 = chi2.ppf([0.025, 0.975], 6)
    bound6 = float(chi2.ppf(0.95, 6))
    summary = {
        "poses": len(t),
        "nees_mean": float(np.mean(n6)),
        "nees_position_mean": float(np.mean(n3)),
        "bound_95_one_sided": bound6,
        "fraction_below_95": float(np.mean(n6 <= bound6)),
        "interval_95_two_sided": [float(lo6), float(hi6)],
        "fraction_in_interval_95": float(np.mean((n6 >= lo6) & (n6 <= hi6))),
        "position_bound_95": float(chi2.ppf(0.95, 3)),
        "fraction_position_below_95": float(np.mean(n3 <= chi2.ppf(0.95, 3))),
        "fraction_within_3sigma": float(np.mean(np.all(np.abs(e) <= 3 * s, axis=1))),
    }
    return Consistency(t, e, s, n6, n3, summary)

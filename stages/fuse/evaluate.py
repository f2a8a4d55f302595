"""Accuracy of a fused session against its ground truth, and its scan-matching residuals.

Both trajectories are compared at the keyframe times (the truth interpolated
there), so that the fused keyframes and the IMU-only baseline are
judged on exactly the same poses.
"""

from __future__ import annotations

import numpy as np
from hybridnav.datasets.groundtruth import StateTrajectory
from hybridnav.stages.fuse.interface import FusionResult
from hybridnav.stages.fuse.metrics import (
    gauge_alignment,
    nees,
    to_evo,
    trajectory_metrics,
)
from hybridnav.stages.fuse.scanmatch import KeyframeMatch


def evaluate(result: FusionResult, states: StateTrajectory, shared_frame: bool) -> dict:
    """Fused and IMU-only metrics, their ratio, and the NEES of the fused keyframes.

    Args:
        shared_frame: the estimate is already in the truth's frame (GNSS, or the
            truth's first pose as gauge); otherwise the first pose's yaw and
            position are aligned for the unaligned figures.
    """
    kf = result.keyframe_t_ns
    inside = (kf >= states.t_ns[0]) & (kf <= states.t_ns[-1])
    kf = kf[inside]
    # The truth is interpolated at the keyframe times (slerp + linear, as evo's
    # interpolation sync does) rather than handed to evo whole: on a long session the full
    # IMU-rate truth would dominate the stage's memory.
    gt = to_evo(kf, states.poses_at(kf), "truth")
    fused = to_evo(kf, result.poses[inside], "fused")
    imu_only = to_evo(kf, result.imu_only_poses[inside], "imu_only")
    gauge = None
    if not shared_frame:
        gauge = gauge_alignment(gt.poses_se3[0], fused.poses_se3[0])
    out = {
        "fused": trajectory_metrics(gt, fused, gauge),
        "imu_only": trajectory_metrics(gt, imu_only, gauge),
        "alignment_for_unaligned": "none (shared frame)" if gauge is None else "first yaw+pos",
    }
    a, b = out["fused"]["ate_se3"]["rmse"], out["imu_only"]["ate_se3"]["rmse"]
    out["imu_only_over_fused_ate"] = b / a if a > 0 else None
    if result.covariances is not None:
        covs = result.covariances[inside]
        out["nees"] = nees(np.asarray(gt.poses_se3), np.asarray(fused.poses_se3), covs, gauge)
    return out


def degenerate_directions(dropped: list[np.ndarray]) -> dict:
    """How many directions the degenerate matches dropped, by what dominates each:
    translation (a tunnel's axis) or yaw (yaw·lever the larger part)."""
    rows = np.vstack(dropped) if dropped else np.zeros((0, 3))
    yaw = np.abs(rows[:, 0]) > np.hypot(rows[:, 1], rows[:, 2])
    return {"total": int(rows.shape[0]), "translation": int((~yaw).sum()), "yaw": int(yaw.sum())}


def scan_match_residuals(
    matches: list[KeyframeMatch], poses: np.ndarray, T_B_L: np.ndarray
) -> dict:
    """ICP quality, and how far each match is from the optimised relative pose in the scan
    plane (yaw and x, y in the laser frame: what a planar match measures)."""
    if not matches:
        return {"matches": 0}
    T_L_B = np.linalg.inv(T_B_L)
    rot, trans = [], []
    for m in matches:
        T_opt_L = T_L_B @ np.linalg.solve(poses[m.target], poses[m.source]) @ T_B_L
        D = np.linalg.solve(m.T_L, T_opt_L)
        rot.append(abs(np.degrees(np.arctan2(D[1, 0], D[0, 0]))))
        trans.append(float(np.hypot(D[0, 3], D[1, 3])))
    fitness = np.array([m.fitness for m in matches])
    rmse = np.array([m.rmse_m for m in matches])

    def stats(x: np.ndarray) -> dict:
        return {
            "median": float(np.median(x)),
            "p95": float(np.percentile(x, 95)),
            "max": float(np.max(x)),
        }

    dropped = [m.dropped for m in matches if m.dropped.shape[0]]
    return {
        "matches": len(matches),
        "degenerate_matches": len(dropped),
        "dropped_directions": degenerate_directions(dropped),
        "icp_fitness": stats(fitness),
        "icp_point_to_plane_rmse_m": stats(rmse),
        "residual_planar_translation_m": stats(np.asarray(trans)),
        "residual_yaw_deg": stats(np.asarray(rot)),
    }

"""Accuracy of a fused session against its ground truth, and its scan-matching residuals.

``evaluate_outputs`` judges the trajectories as they are written (the TUM files of
``OUT/<dataset>/``), with ``stages.fuse.metrics``: the fuse stage calls it on its
work folder for ``fuse_metrics.json`` and the report calls it on the output folder
for its figures, so both show one figure for each trajectory, equal to what evo
computes on the same files.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.stages.fuse.metrics import (
    RPE_DELTAS_M,
    Consistency,
    TrajectoryErrors,
    consistency,
    evaluate,
    read_tum,
)
from hybridnav.stages.fuse.scanmatch import KeyframeMatch

TRAJECTORIES = {
    "gt": "trajectory_gt.tum",
    "fused": "trajectory_fused.tum",
    "imu_only": "trajectory_imu_only.tum",
}
"""The trajectory files of a fuse output, by role."""
FUSED_COV = "trajectory_fused_cov.csv"


@dataclass
class Evaluation:
    """The figures of every estimate of one output folder, and the fused consistency."""

    estimates: list[TrajectoryErrors] = field(default_factory=list)
    consistency: Consistency | None = None
    gauge: bool = False

    def summary(self) -> dict[str, Any]:
        """The ``evaluation`` block of ``fuse_metrics.json`` (and ``trajectory`` of metrics)."""
        out: dict[str, Any] = {e.name: e.summary for e in self.estimates}
        out["alignment_for_unaligned"] = "first yaw+pos" if self.gauge else "none (shared frame)"
        by_name = {e.name: e.summary for e in self.estimates}
        if "fused" in by_name and "imu_only" in by_name:
            a = by_name["fused"]["ate_se3"]["rmse"]
            b = by_name["imu_only"]["ate_se3"]["rmse"]
            out["imu_only_over_fused_ate"] = b / a if a > 0 else None
        if self.consistency is not None:
            out["nees"] = self.consistency.summary
        return out


def evaluate_outputs(
    folder: Path, gauge: bool, segments_m: tuple[float, ...] = RPE_DELTAS_M
) -> Evaluation | None:
    """Evaluate the fused and IMU-only TUM files of ``folder`` against its truth file.

    Args:
        gauge: the estimates' world is not the truth's (see ``metrics.evaluate``).

    Returns ``None`` when the folder has no truth trajectory.
    """
    if not (folder / TRAJECTORIES["gt"]).is_file():
        return None
    gt = read_tum(folder / TRAJECTORIES["gt"])
    ev = Evaluation(gauge=gauge)
    for name in ("fused", "imu_only"):
        path = folder / TRAJECTORIES[name]
        if path.is_file():
            errors = evaluate(name, gt, read_tum(path), gauge, segments_m)
            if errors is not None:
                ev.estimates.append(errors)
    if (folder / FUSED_COV).is_file() and (folder / TRAJECTORIES["fused"]).is_file():
        fused = read_tum(folder / TRAJECTORIES["fused"])
        ev.consistency = consistency(gt, fused, folder / FUSED_COV, gauge)
    return ev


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
    rot, trans = [], []
    for m in matches:
        D = m.residual_L(poses, T_B_L)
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

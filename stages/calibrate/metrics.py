"""Figures of a calibration: errors against the truth (SPEC 7) and the paper's detection shares.

* rotation error ``∠(R̂ R̄ᵀ)`` (deg), translation error ``‖t̂ − t̄‖`` (mm), δ_t (eq. 10);
* the error in each tangent direction over the reported σ (covariance honesty);
* Δp23 and Δp_B3, signed means over the views a method used (Table 1): the
  paper and Hoang methods report their own p23 and p_B3; for the joint
  method they are where its estimate puts the scan line's cuts of the stand's
  left edge and diagonal;
* paper Fig. 7: of the laser points the segmentation put on the stand, the
  share that the estimate projects inside the stand's outline in the image
  (detected) and the share outside it (rejected).
"""

from __future__ import annotations

import math
from typing import Any

import numpy as np
from hybridnav.datasets.geometry import invert_T, rotation_angle_deg, transform_points
from hybridnav.datasets.groundtruth import GroundTruth
from hybridnav.datasets.stands import CheckerboardStand, plate_polygons_O
from hybridnav.stages.calibrate.jointdata import edge_lines_O
from hybridnav.stages.calibrate.observations import View
from hybridnav.stages.calibrate.posemath import local, project
from hybridnav.stages.calibrate.results import MethodResult
from matplotlib.path import Path as MplPath


def extrinsic_errors(T_est: np.ndarray, T_true: np.ndarray) -> dict[str, Any]:
    """SPEC §2's errors of a ``T_CL``: rotation (deg), translation (mm) and δ_t in percent
    (paper eq. 10, the unit of paper Table 1): the one definition every report uses."""
    dt = T_est[:3, 3] - T_true[:3, 3]
    norm = float(np.linalg.norm(T_true[:3, 3]))
    return {
        "rotation_error_deg": rotation_angle_deg(T_est[:3, :3], T_true[:3, :3]),
        "translation_error_mm": 1000.0 * float(np.linalg.norm(dt)),
        "translation_error_xyz_mm": (1000.0 * dt).tolist(),
        "delta_t_percent": 100.0 * float(np.linalg.norm(dt)) / norm if norm > 0 else None,
    }


def pose_errors(T_est: np.ndarray, T_true: np.ndarray, cov: np.ndarray) -> dict[str, Any]:
    """``extrinsic_errors`` and the tangent error over σ per component."""
    sigma = np.sqrt(np.maximum(np.diag(cov), 0.0))
    err = local(T_est, T_true)
    return {
        **extrinsic_errors(T_est, T_true),
        "tangent_error": err.tolist(),
        "error_over_sigma": (err / np.maximum(sigma, 1e-300)).tolist(),
    }


def inside_outline(view: View, stand, T_C_L: np.ndarray, K: np.ndarray) -> tuple[int, int]:
    """(inside, outside) counts of the view's stand laser points projected through ``T_C_L``."""
    assert view.laser is not None and view.target is not None
    polys = [MplPath(project(view.target.T_C_O, p, K)) for p in plate_polygons_O(stand)]
    inside = outside = 0
    for seg in view.laser.segments.values():
        uv = project(T_C_L, seg.points_L, K)
        hit = np.zeros(len(uv), dtype=bool)
        for poly in polys:
            hit |= poly.contains_points(uv)
        inside += int(hit.sum())
        outside += int((~hit).sum())
    return inside, outside


def implied_features(view: View, stand, T_C_L: np.ndarray) -> dict[str, float]:
    """p23 and p_B3 where ``T_C_L`` (with the view's plate pose) puts the scan line's cuts."""
    assert view.target is not None
    T_L_O = invert_T(T_C_L) @ view.target.T_C_O
    lines = edge_lines_O(stand)
    cuts = {}
    for name in ("p2", "p3"):
        P0, D = lines[name]
        p = transform_points(T_L_O, P0)
        d = T_L_O[:3, :3] @ D
        if abs(d[2]) < 1e-12:
            return {}
        cuts[name] = P0 + (-p[2] / d[2]) * D
    B = np.array([0.0, *stand.corner_yz("B")])
    return {
        "p23": float(np.linalg.norm(cuts["p2"] - cuts["p3"])),
        "pB3": float(np.linalg.norm(cuts["p3"] - B)),
    }


def feature_errors(
    res: MethodResult, views: list[View], stand, truth: GroundTruth | None
) -> dict[str, float | None]:
    """Signed mean Δp23 and Δp_B3 over the views the method used (``None`` without truth)."""
    if truth is None or truth.features is None or isinstance(stand, CheckerboardStand):
        return {"dp23_mean_m": None, "dpB3_mean_m": None}
    index = {int(t): i for i, t in enumerate(truth.features.t_ns)}
    d23, dB3 = [], []
    for v in views:
        o = res.outcomes.get(v.t_ns)
        if o is None or not o.accepted or v.t_ns not in index:
            continue
        i = index[v.t_ns]
        f = res.features.get(v.t_ns) or implied_features(v, stand, res.T_C_L)
        if "p23" in f and math.isfinite(truth.features.p23[i]):
            d23.append(float(f["p23"]) - float(truth.features.p23[i]))
        if "pB3" in f and math.isfinite(truth.features.pB3[i]):
            dB3.append(float(f["pB3"]) - float(truth.features.pB3[i]))
    return {
        "dp23_mean_m": float(np.mean(d23)) if d23 else None,
        "dpB3_mean_m": float(np.mean(dB3)) if dB3 else None,
    }


def detection_shares(res: MethodResult, views: list[View], stand, K: np.ndarray) -> dict[str, Any]:
    """Paper Fig. 7: stand laser points inside / outside the stand's image outline."""
    inside = outside = 0
    for v in views:
        o = res.outcomes.get(v.t_ns)
        if o is None or not o.accepted or v.laser is None:
            continue
        a, b = inside_outline(v, stand, res.T_C_L, K)
        inside += a
        outside += b
    total = inside + outside
    return {
        "laser_points_detected": inside,
        "laser_points_rejected": outside,
        "detected_share": inside / total if total else None,
    }


def method_metrics(
    res: MethodResult, views: list[View], stand, K: np.ndarray, truth: GroundTruth | None
) -> dict[str, Any]:
    """Every figure of one method (errors only when the truth is known)."""
    sigma = np.sqrt(np.maximum(np.diag(res.covariance), 0.0))
    out: dict[str, Any] = {
        "views_used": res.used,
        "views_rejected": len(views) - res.used,
        "sigma": {
            "rotation_deg": np.degrees(sigma[:3]).tolist(),
            "translation_mm": (1000.0 * sigma[3:]).tolist(),
        },
        "laser_rms_m": res.laser_rms_m,
        "reprojection_rms_px": res.reprojection_rms_px,
        "warnings": list(res.warnings),
    }
    if res.edge_offset is not None:
        out["edge_offset_increments"] = {"value": res.edge_offset[0], "sigma": res.edge_offset[1]}
    if res.observability is not None:
        out["observability"] = res.observability
    out.update(detection_shares(res, views, stand, K))
    if truth is not None and truth.T_C_L is not None:
        out.update(pose_errors(res.T_C_L, truth.T_C_L, res.covariance))
    out.update(feature_errors(res, views, stand, truth))
    return out

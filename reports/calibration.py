"""The calibration outputs read back for the report, and their errors against the truth.

Reads what the calibrate stage wrote beside a ``calibration.yaml``: the chosen
estimate, ``calibration_<method>.yaml`` of every other method,
``calibration_views.csv``, ``calibrate_metrics.json`` and ``overlays/``.  A
navigation run given ``--calibration X/calibration.yaml`` shows the section of
the calibration in X.  Errors follow SPEC section 2: rotation error
``∠(R̂ R̄ᵀ)``, translation error ``‖t̂ − t̄‖`` and the paper's ``δ_t`` (eq. 10).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.yamlio import load_yaml, matrix_from_yaml
from hybridnav.stages.calibrate.metrics import extrinsic_errors

SIGMA_WARN_MM = 10.0
"""A translation direction with a one-sigma uncertainty above this is reported as weak."""
SIGMA_WARN_DEG = 0.5
"""Same for a rotation direction."""
AXES = ("x", "y", "z")


@dataclass(frozen=True)
class Estimate:
    """One method's ``T_CL`` with its covariance (tangent: rotation, then translation)."""

    method: str
    file: str
    T_C_L: np.ndarray
    covariance: np.ndarray | None
    chosen: bool
    info: dict[str, Any]
    """The rest of the file (views, residuals, stand), as written."""


def read_estimate(path: Path, chosen: bool) -> Estimate:
    """One ``calibration*.yaml`` (SPEC section 6)."""
    data = load_yaml(path)
    if not isinstance(data, dict) or "T_CL" not in data:
        raise DatasetError(path, "no T_CL in the calibration file")
    try:
        T = matrix_from_yaml(data["T_CL"], (4, 4))
        cov = matrix_from_yaml(data["covariance"], (6, 6)) if "covariance" in data else None
    except ValueError as exc:
        raise DatasetError(path, str(exc)) from exc
    method = str(data.get("method", path.stem.removeprefix("calibration_")))
    info = {k: v for k, v in data.items() if k not in ("T_CL", "covariance")}
    return Estimate(method, path.name, T, cov, chosen, info)


def read_estimates(folder: Path) -> list[Estimate]:
    """The chosen estimate first, then every other method's, in name order."""
    chosen = folder / "calibration.yaml"
    found = [read_estimate(chosen, True)] if chosen.is_file() else []
    for path in sorted(folder.glob("calibration_*.yaml")):
        est = read_estimate(path, False)
        if not found or est.method != found[0].method:
            found.append(est)
    return found


def sigmas(cov: np.ndarray) -> dict[str, list[float]]:
    """One-sigma uncertainty per axis: rotation in degrees, translation in millimetres."""
    d = np.sqrt(np.clip(np.diag(cov), 0.0, None))
    return {"rotation_deg": np.degrees(d[:3]).tolist(), "translation_mm": (1000 * d[3:]).tolist()}


def observability_warnings(cov: np.ndarray) -> list[str]:
    """Directions of ``T_CL`` the views constrain weakly (largest-eigenvalue directions)."""
    out = []
    for name, block, scale, limit, unit in (
        ("rotation", cov[:3, :3], np.degrees(1.0), SIGMA_WARN_DEG, "deg"),
        ("translation", cov[3:, 3:], 1000.0, SIGMA_WARN_MM, "mm"),
    ):
        values, vectors = np.linalg.eigh(block)
        sigma = float(np.sqrt(max(values[-1], 0.0))) * scale
        if sigma > limit:
            v = vectors[:, -1] * np.sign(vectors[np.argmax(np.abs(vectors[:, -1])), -1])
            direction = ", ".join(f"{a} {c:+.2f}" for a, c in zip(AXES, v, strict=True))
            out.append(
                f"{name} of T_CL weakly observed: σ = {sigma:.3g} {unit} along ({direction}) "
                "of the laser frame; add views that tilt the stand about other axes"
            )
    return out


def read_views(path: Path) -> pd.DataFrame | None:
    """``calibration_views.csv`` as a table (header names as written, ``#`` stripped)."""
    if not path.is_file():
        return None
    table = pd.read_csv(path)
    table.columns = [str(c).lstrip("#").strip() for c in table.columns]
    return table


def accepted_mask(views: pd.DataFrame, column: str = "accepted") -> np.ndarray:
    """Which views the calibration used (column ``accepted``: bool, 0/1 or yes/no)."""
    col = views[column]
    if col.dtype == bool:
        return col.to_numpy()
    return col.astype(str).str.lower().isin(("1", "true", "yes", "y")).to_numpy()


def _warnings(est: Estimate) -> list[str]:
    """The calibrate stage's own warnings when the file carries them (one home for the
    observability rule); the covariance's weak directions for a file that has none."""
    if "warnings" in est.info:
        return [str(w) for w in est.info["warnings"] or []]
    return observability_warnings(est.covariance) if est.covariance is not None else []


def summary(
    estimates: list[Estimate],
    T_true: np.ndarray | None,
    views: pd.DataFrame | None,
    stage_metrics: dict[str, Any] | None,
) -> dict[str, Any]:
    """``metrics.json["calibration"]``: every method's estimate, its errors and uncertainty."""
    methods = []
    for est in estimates:
        entry: dict[str, Any] = {
            "method": est.method,
            "file": est.file,
            "chosen": est.chosen,
            "T_CL": est.T_C_L.tolist(),
            "views": est.info.get("views"),
            "residuals": est.info.get("residuals"),
            "errors": extrinsic_errors(est.T_C_L, T_true) if T_true is not None else None,
            "sigma": sigmas(est.covariance) if est.covariance is not None else None,
            "warnings": _warnings(est),
        }
        methods.append(entry)
    if stage_metrics is not None:  # timings go to cost.csv, not into metrics.json
        stage_metrics = {k: v for k, v in stage_metrics.items() if k != "timings_s"}
    out: dict[str, Any] = {"methods": methods, "stage": stage_metrics}
    if views is not None and "accepted" in views:
        ok = accepted_mask(views)
        reasons = views.loc[~ok, "reason"].astype(str).value_counts() if "reason" in views else {}
        out["views"] = {
            "total": len(views),
            "accepted": int(np.count_nonzero(ok)),
            "rejected": int(np.count_nonzero(~ok)),
            "reasons": {str(k): int(v) for k, v in dict(reasons).items()},
        }
    return out

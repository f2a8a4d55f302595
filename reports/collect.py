"""Everything the report shows, read from the stage outputs of one dataset and evaluated.

``collect`` reads ``OUT/<dataset>/`` (and, for a navigation run calibrated with
``--calibration X/calibration.yaml``, the calibrate outputs in X) without
recomputing any stage, evaluates the trajectories with evo and the calibration
against the truth, and returns both ``metrics.json``'s content and the arrays
the figures need.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from hybridnav.datasets.dataset import Dataset
from hybridnav.reports import calibration as calib
from hybridnav.reports.config import ReportConfig
from hybridnav.reports.metrics import cost_table, read_json, stage_notes
from hybridnav.reports.trajectory import (
    Consistency,
    EstimateEval,
    consistency,
    evaluate,
    read_tum,
)
from hybridnav.stages.contract import StageRecord
from hybridnav.stages.map.cloud import MapCloud, read_ply

TRAJECTORIES = {
    "gt": "trajectory_gt.tum",
    "fused": "trajectory_fused.tum",
    "imu_only": "trajectory_imu_only.tum",
}
FUSED_DENSE = "trajectory_fused_dense.tum"
FUSED_COV = "trajectory_fused_cov.csv"


@dataclass
class Collected:
    """The report's inputs: ``metrics`` (-> metrics.json) and what the figures draw."""

    out_dir: Path
    metrics: dict[str, Any]
    paths: dict[str, np.ndarray] = field(default_factory=dict)
    """(N, 3) positions of each trajectory for the top view."""
    evals: list[EstimateEval] = field(default_factory=list)
    consistency: Consistency | None = None
    calibration_dir: Path | None = None
    estimates: list[calib.Estimate] = field(default_factory=list)
    views: pd.DataFrame | None = None
    cloud: MapCloud | None = None
    notes: dict[str, list[str]] = field(default_factory=dict)


def calibration_dir(out_dir: Path, kind: str, calibration: Path | None) -> Path | None:
    """Where the calibrate outputs shown in the report live (None: no calibration section)."""
    if kind == "calibration":
        return out_dir if (out_dir / "calibration.yaml").is_file() else None
    if calibration is not None and calibration.is_file():
        return calibration.resolve().parent
    return None


def _trajectories(c: Collected, config: ReportConfig) -> dict[str, Any] | None:
    found = {n: c.out_dir / f for n, f in TRAJECTORIES.items() if (c.out_dir / f).is_file()}
    if not found:
        return None
    trajs = {n: read_tum(p) for n, p in found.items()}
    dense = c.out_dir / FUSED_DENSE
    for name, traj in trajs.items():
        c.paths[name] = np.asarray(traj.positions_xyz)
    if dense.is_file():
        c.paths["fused"] = np.asarray(read_tum(dense).positions_xyz)
    out: dict[str, Any] = {"files": {n: p.name for n, p in found.items()}}
    if "gt" not in trajs:
        return out
    for name in ("fused", "imu_only"):
        if name in trajs:
            ev = evaluate(name, trajs["gt"], trajs[name], config.rpe_segments_m)
            if ev is not None:
                c.evals.append(ev)
                out[name] = ev.summary
    if "fused" in trajs and (c.out_dir / FUSED_COV).is_file():
        c.consistency = consistency(trajs["gt"], trajs["fused"], c.out_dir / FUSED_COV)
        out["consistency"] = c.consistency.summary if c.consistency is not None else None
    return out


def _calibration(c: Collected, ds: Dataset) -> dict[str, Any] | None:
    folder = c.calibration_dir
    if folder is None:
        return None
    c.estimates = calib.read_estimates(folder)
    c.views = calib.read_views(folder / "calibration_views.csv")
    truth = ds.ground_truth.T_C_L if ds.ground_truth is not None else None
    out = calib.summary(c.estimates, truth, c.views, read_json(folder / "calibrate_metrics.json"))
    out["source"] = str(folder)
    return out


def collect(
    out_dir: Path,
    ds: Dataset,
    calibration: Path | None,
    config: ReportConfig,
    earlier: Sequence[StageRecord] = (),
) -> Collected:
    """Read and evaluate every output of ``OUT/<dataset>/`` the report shows.

    Args:
        earlier: the runner's records of the stages before the report (costs, notes).
    """
    gt = ds.ground_truth
    c = Collected(out_dir=out_dir, metrics={})
    c.calibration_dir = calibration_dir(out_dir, ds.info.kind, calibration)
    c.notes = stage_notes(earlier)
    map_metrics = read_json(out_dir / "map_metrics.json")
    if (out_dir / "map.ply").is_file():
        c.cloud = read_ply(out_dir / "map.ply")
    c.metrics = {
        "dataset": {
            "name": ds.name,
            "kind": ds.info.kind,
            "root": str(Path(ds.root).resolve()),
            "calibration": str(calibration.resolve()) if calibration is not None else None,
            "sensors": ds.sensors,
            "ground_truth": [f.name for f in fields(gt) if getattr(gt, f.name) is not None]
            if gt is not None
            else [],
        },
        "inspect": read_json(out_dir / "inspect.json"),
        "calibration": _calibration(c, ds),
        "fusion": read_json(out_dir / "fuse_metrics.json"),
        "trajectory": _trajectories(c, config),
        "map": map_metrics,
        "cost": cost_table(earlier),
        "notes": c.notes,
    }
    return c

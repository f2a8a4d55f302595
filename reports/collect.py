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
from hybridnav.stages.contract import StageRecord
from hybridnav.stages.fuse.evaluate import TRAJECTORIES, evaluate_outputs
from hybridnav.stages.fuse.metrics import Consistency, TrajectoryErrors, read_tum
from hybridnav.stages.map.cloud import MapCloud, read_ply

FUSED_DENSE = "trajectory_fused_dense.tum"


@dataclass
class Collected:
    """The report's inputs: ``metrics`` (-> metrics.json) and what the figures draw."""

    out_dir: Path
    metrics: dict[str, Any]
    paths: dict[str, np.ndarray] = field(default_factory=dict)
    """(N, 3) positions of each trajectory for the top view."""
    evals: list[TrajectoryErrors] = field(default_factory=list)
    consistency: Consistency | None = None
    calibration_dir: Path | None = None
    estimates: list[calib.Estimate] = field(default_factory=list)
    views: pd.DataFrame | None = None
    cloud: MapCloud | None = None
    notes: dict[str, list[str]] = field(default_factory=dict)
    cost: dict[str, dict[str, float | None]] = field(default_factory=dict)
    """Each earlier stage's timings and memory: ``cost.csv`` and the cost figure only, never
    ``metrics.json`` or the report's text, which two runs of the same inputs must give
    byte for byte (docs/decisions/23-reproducible-reports.md)."""


def calibration_dir(out_dir: Path, kind: str, calibration: Path | None) -> Path | None:
    """Where the calibrate outputs shown in the report live (None: no calibration section)."""
    if kind == "calibration":
        return out_dir if (out_dir / "calibration.yaml").is_file() else None
    if calibration is not None and calibration.is_file():
        return calibration.resolve().parent
    return None


def _trajectories(
    c: Collected, config: ReportConfig, fusion: dict[str, Any] | None
) -> dict[str, Any] | None:
    """The trajectory files and their evaluation: the same function, on the same files, as
    the fuse stage's ``evaluation`` (``stages.fuse.evaluate``), so the two agree exactly."""
    found = {n: c.out_dir / f for n, f in TRAJECTORIES.items() if (c.out_dir / f).is_file()}
    if not found:
        return None
    for name, path in found.items():
        c.paths[name] = np.asarray(read_tum(path).positions_xyz)
    dense = c.out_dir / FUSED_DENSE
    if dense.is_file():
        c.paths["fused"] = np.asarray(read_tum(dense).positions_xyz)
    out: dict[str, Any] = {"files": {n: p.name for n, p in found.items()}}
    gauge = (fusion or {}).get("world_frame") == "gauge"
    evaluation = evaluate_outputs(c.out_dir, gauge, config.rpe_segments_m)
    if evaluation is not None:
        c.evals = evaluation.estimates
        c.consistency = evaluation.consistency
        out.update(evaluation.summary())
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
    c.cost = cost_table(earlier)
    map_metrics = read_json(out_dir / "map_metrics.json")
    fusion = read_json(out_dir / "fuse_metrics.json")
    if fusion is not None:
        # Its evaluation is the report's ``trajectory`` section: one figure, one place.
        fusion = {k: v for k, v in fusion.items() if k != "evaluation"}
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
        "fusion": fusion,
        "trajectory": _trajectories(c, config, fusion),
        "map": map_metrics,
        "notes": c.notes,
    }
    return c

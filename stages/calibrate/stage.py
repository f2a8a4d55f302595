"""The calibrate stage function: a calibration session in, ``calibration.yaml`` and friends out."""

from __future__ import annotations

import time
from typing import Any

from hybridnav.datasets.atomic import write_text
from hybridnav.datasets.dataset import Dataset
from hybridnav.stages.calibrate.bootstrap import bootstrap_spread
from hybridnav.stages.calibrate.calibrate import CalibrationRun, calibrate_dataset
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.honest_sigma import reconcile
from hybridnav.stages.calibrate.metrics import method_metrics
from hybridnav.stages.calibrate.outputs import (
    stand_poses_csv,
    views_csv,
    write_calibrations,
    write_json,
)
from hybridnav.stages.calibrate.overlays import write_overlays
from hybridnav.stages.calibrate.views import RawView
from hybridnav.stages.contract import StageContext


def metrics_document(run: CalibrationRun, ds: Dataset, config: CalibrateConfig) -> dict[str, Any]:
    """``calibrate_metrics.json``: every method's figures, failures, view counts, timings."""
    K = ds.cameras[config.camera].K
    truth = ds.ground_truth
    valid = sum(v.valid for v in run.views)
    reasons: dict[str, int] = {}
    for v in run.views:
        if v.reason:
            key = v.reason.split(":")[0]
            reasons[key] = reasons.get(key, 0) + 1
    return {
        "stand": run.stand.type,  # type: ignore[attr-defined]
        "chosen": run.chosen,
        "views": {
            "total": len(run.views),
            "valid": valid,
            "rejected": len(run.views) - valid,
            "rejected_by": reasons,
        },
        "methods": {
            m: method_metrics(r, run.views, run.stand, K, truth) for m, r in run.results.items()
        },
        "failures": dict(run.failures),
        "edge_response": run.edge_response.as_dict() if run.edge_response else None,
        "notes": list(run.notes),
        "nominal_guide": run.guess is not None,
        "has_truth": bool(truth is not None and truth.T_C_L is not None),
    }


def write_outputs(
    folder, run: CalibrationRun, raw: list[RawView], ds: Dataset, config: CalibrateConfig
) -> dict[str, Any]:
    """Every output file of the stage into ``folder``; returns the metrics document.

    The view bootstrap runs first: where it is wider than the chosen method's covariance,
    the covariance written to ``calibration.yaml`` is the wider (``honest_sigma.py``).
    """
    chosen = run.results[run.chosen]
    spread, honest = chosen.bootstrap, chosen.honest_sigma
    if config.bootstrap > 0 and spread is None:  # a method without its own bootstrap
        t0 = time.perf_counter()
        spread = bootstrap_spread(run, ds.cameras[config.camera].K, config)
        spread["wall_s"] = time.perf_counter() - t0
        run.results[run.chosen], honest = reconcile(chosen, spread)
    write_calibrations(folder, run, config, ds.cameras[config.camera])
    write_text(folder / "calibration_views.csv", views_csv(run))
    write_text(folder / "calibration_stand_poses.csv", stand_poses_csv(run))
    metrics = metrics_document(run, ds, config)
    if config.overlays:
        chosen = run.results[run.chosen]
        statuses = {
            v.t_ns: f"{run.chosen}: "
            + ("accepted" if chosen.outcomes[v.t_ns].accepted else chosen.outcomes[v.t_ns].reason)
            for v in run.views
        }
        frames = {f.t_ns: f for f in ds.frames(config.camera)}
        write_overlays(
            folder / "overlays",
            frames,
            raw,
            run.views,
            chosen.T_C_L,
            ds.cameras[config.camera],
            statuses,
            config.overlay_scale,
        )
    if spread is not None:
        metrics["bootstrap"] = spread
    if honest is not None:
        metrics["honest_sigma"] = {"method": run.chosen, **honest.as_dict()}
    metrics["timings_s"] = dict(run.timings)
    write_json(folder / "calibrate_metrics.json", metrics)
    return metrics


def run(ctx: StageContext) -> None:
    """Calibrate ``T_CL`` on the session and write the outputs into ``ctx.work_dir``."""
    config = ctx.config
    assert isinstance(config, CalibrateConfig)
    ds = ctx.dataset
    run_, raw = calibrate_dataset(ds, config, ctx.progress)
    write_outputs(ctx.work_dir, run_, raw, ds, config)
    chosen = run_.results[run_.chosen]
    ctx.notes.append(
        f"calibrate: {run_.chosen} used {chosen.used} of {len(run_.views)} views; "
        f"{sum(not v.valid for v in run_.views)} failed the valid-view rule"
    )
    for method, res in run_.results.items():
        ctx.notes.extend(f"{method}: {w}" for w in res.warnings)
    ctx.notes.extend(f"{m} failed: {why}" for m, why in run_.failures.items())

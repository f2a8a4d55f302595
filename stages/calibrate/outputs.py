"""The calibrate stage's files (SPEC section 6).

* ``calibration.yaml``: the chosen estimate (joint when it ran), SPEC keys
  (``T_CL``, ``covariance``, ``method``, ``stand``, ``views``, ``residuals``)
  plus ``sigma`` (the covariance's square-rooted diagonal, deg and mm),
  ``warnings``, ``camera`` and ``laser``;
* ``calibration_<method>.yaml``: the same for every method that ran;
* the chosen estimate's exports for other tools (Kalibr, URDF, tf2, JSON; ``exports.py``);
* ``calibration_views.csv``: one row per view (columns in ``VIEW_COLUMNS``);
  empty cells where a value does not exist, never NaN;
* ``calibration_stand_poses.csv``: the stand pose ``T_C_O`` the camera measured in every
  view where the target was found (rings or corners), in the columns of the simulator's
  ``groundtruth/stand_poses.csv``, so that the recording can show the stand poses of a
  real session, which has no truth;
* ``calibrate_metrics.json``: per method, the figures of ``metrics.py``
  (errors against the truth when the dataset has it), failures, timings.
"""

from __future__ import annotations

import csv
import io
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.datasets.atomic import write_text
from hybridnav.datasets.groundtruth import STAND_POSE_COLUMNS
from hybridnav.datasets.sensors import CameraConfig
from hybridnav.datasets.yamlio import dump_yaml, matrix_to_yaml, to_plain
from hybridnav.stages.calibrate.calibrate import CalibrationRun
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.exports import write_exports
from hybridnav.stages.calibrate.results import MethodResult

VIEW_COLUMNS = (
    "#timestamp [ns]", "accepted", "reason", "n_scans",
    "target_points", "target_fit_rms [px]", "target_reproj_rms [px]",
    "p2_x [m]", "p2_y [m]", "p3_x [m]", "p3_y [m]", "p4_x [m]", "p4_y [m]",
    "p23 [m]", "p34 [m]", "p34_line [m]", "pB3 [m]", "alpha_root",
)  # fmt: skip
"""Fixed columns of ``calibration_views.csv``; then ``accepted_<method>`` and
``residual_<method>`` for every method run.  ``accepted``/``reason`` are the chosen
method's; p2…p4 are in the laser frame (scan plane); p23, p34 (‖p3 − p4‖), p34_line
(along the line), pB3 and alpha_root are the paper's (Hoang's on hoang2014)."""


def calibration_document(
    res: MethodResult, run: CalibrationRun, config: CalibrateConfig
) -> dict[str, Any]:
    """The mapping written to ``calibration.yaml`` for one method's result."""
    sigma = np.sqrt(np.maximum(np.diag(res.covariance), 0.0))
    total = len(run.views)
    return {
        "T_CL": matrix_to_yaml(res.T_C_L),
        "covariance": matrix_to_yaml(res.covariance),
        "method": res.method,
        "stand": run.stand.model_dump(mode="json"),  # type: ignore[attr-defined]
        "views": {"total": total, "used": res.used, "rejected": total - res.used},
        "residuals": {
            "laser_rms_m": res.laser_rms_m,
            "reprojection_rms_px": res.reprojection_rms_px,
        },
        "sigma": {
            "rotation_deg": [float(math.degrees(s)) for s in sigma[:3]],
            "translation_mm": [float(1000.0 * s) for s in sigma[3:]],
        },
        "camera": config.camera,
        "laser": config.laser,
        "warnings": list(res.warnings),
    }


def write_calibrations(
    folder: Path, run: CalibrationRun, config: CalibrateConfig, camera: CameraConfig
) -> list[str]:
    """``calibration.yaml``, ``calibration_<method>.yaml`` and the chosen estimate's
    exports (``exports.py``); returns the file names."""
    names = []
    for method, res in run.results.items():
        name = f"calibration_{method}.yaml"
        dump_yaml(folder / name, calibration_document(res, run, config))
        names.append(name)
    chosen = run.results[run.chosen]
    document = calibration_document(chosen, run, config)
    dump_yaml(folder / "calibration.yaml", document)
    exports = write_exports(folder, document, chosen.T_C_L, chosen.covariance, camera)
    return ["calibration.yaml", *names, *exports]


def _num(x: float | None, digits: int = 6) -> str:
    if x is None or not math.isfinite(float(x)):
        return ""
    return f"{float(x):.{digits}f}"


def views_csv(run: CalibrationRun) -> str:
    """Text of ``calibration_views.csv``."""
    chosen = run.results[run.chosen]
    methods = list(run.results)
    feats = next((r.features for r in run.results.values() if r.features), {})
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(
        [*VIEW_COLUMNS, *(f"accepted_{m}" for m in methods), *(f"residual_{m}" for m in methods)]
    )
    for v in run.views:
        o = chosen.outcomes.get(v.t_ns)
        row: list[str] = [
            str(v.t_ns),
            str(int(bool(o and o.accepted))),
            (o.reason if o else v.reason) or "",
            str(v.n_scans),
        ]
        if v.target is not None:
            fit = v.target.fit_rms_px
            row += [
                str(len(v.target.points_O)),
                _num(float(np.sqrt(np.mean(fit**2))) if len(fit) else None, 4),
                _num(v.target.reproj_rms_px, 4),
            ]
        else:
            row += ["0", "", ""]
        for name in ("p2", "p3", "p4"):
            e = v.laser.edges.get(name) if v.laser is not None else None
            row += [_num(e.point_L[0]), _num(e.point_L[1])] if e is not None else ["", ""]
        f = feats.get(v.t_ns, {})
        row += [
            _num(f.get("p23")),
            _num(f.get("p34")),
            _num(f.get("p34_line")),
            _num(f.get("pB3")),
            str(f.get("alpha_root", "")),
        ]  # type: ignore[arg-type]
        for m in methods:
            om = run.results[m].outcomes.get(v.t_ns)
            row.append(str(int(bool(om and om.accepted))))
        for m in methods:
            om = run.results[m].outcomes.get(v.t_ns)
            row.append(_num(om.residual if om else None, 4))
        w.writerow(row)
    return buf.getvalue()


def stand_poses_csv(run: CalibrationRun) -> str:
    """Text of ``calibration_stand_poses.csv``: ``T_C_O`` of every view with a target."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(STAND_POSE_COLUMNS)
    for v in run.views:
        if v.target is not None:
            w.writerow([str(v.t_ns), *(f"{x:.9f}" for x in np.asarray(v.target.T_C_O).ravel())])
    return buf.getvalue()


def write_json(path: Path, data: dict[str, Any]) -> None:
    """JSON with NaN and infinities turned into null (docs/interfaces.md: no NaN in metrics)."""
    write_text(path, json.dumps(_clean(to_plain(data)), indent=2, sort_keys=False) + "\n")


def _clean(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value

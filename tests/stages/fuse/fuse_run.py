"""Run the fuse stage on a dataset folder the way the runner does (a StageContext)."""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

from hybridnav.datasets.native import open_native
from hybridnav.stages.contract import StageContext
from hybridnav.stages.fuse import STAGE
from hybridnav.stages.fuse.config import FuseConfig

NOISE_FREE = {
    "scan_matching": {"min_sigma_m": 0.002, "min_sigma_rad": 0.00005},
    "hybrid": {"bearing_sigma_px": 1.0, "line_tolerance_px": 1.5},
    "frontend": {"max_features": 150},
}
"""Noise-free sensors warrant tighter noise than the defaults (tuned on noisy sessions):
lower floors on the ICP sigma (with 0.2 mrad in yaw, above today's default, this 10 s
session's unaligned error is 10.5 mm; with 0.05 mrad 9.0 mm), one-pixel features, more
of them, and laser ranges for features up to 1.5 px from the line (the default 0.75 px
was chosen on the noisy 5-minute benchmark sessions; on this 10 s session it halves the
hybrid ranges and the unaligned error reaches 1.1 cm)."""


def run_fuse(
    dataset: Path,
    out: Path,
    config: dict[str, Any] | None = None,
    calibration: bool = True,
    calibration_file: Path | None = None,
) -> tuple[dict, StageContext]:
    """Fuse ``dataset`` into ``out`` (with its true T_CL unless told not to, or with
    ``calibration_file``)."""
    out.mkdir(parents=True, exist_ok=True)
    calib = dataset / "groundtruth" / "calibration.yaml" if calibration else None
    calib = calibration_file or calib
    ctx = StageContext(
        dataset=open_native(dataset),
        out_dir=out,
        work_dir=out,
        config=FuseConfig.model_validate(config or {}),
        calibration=calib,
    )
    STAGE.run(ctx)
    return json.loads((out / "fuse_metrics.json").read_text()), ctx

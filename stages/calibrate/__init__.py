"""The calibrate stage: the laser→camera extrinsic ``T_CL`` from a calibration session.

Four methods (SPEC section 1, paper eq. 1–10): ``paper`` (Morozov et al. 2024 on the
modified stand), ``hoang`` (Hoang et al. 2014, the original stand), ``checkerboard``
(Zhang & Pless 2004) and ``joint`` (every constraint of every view at once, with its
covariance).
"""

from __future__ import annotations

from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.exports import EXPORTS
from hybridnav.stages.calibrate.stage import run
from hybridnav.stages.contract import Stage

STAGE = Stage(
    name="calibrate",
    kinds=("calibration",),
    needs=("ingest",),
    outputs=(
        "calibration.yaml",
        "calibration_*.yaml",
        "calibration_views.csv",
        "calibration_stand_poses.csv",
        "calibrate_metrics.json",
        *EXPORTS,
    ),
    run=run,
    config_model=CalibrateConfig,
)

__all__ = ["STAGE", "CalibrateConfig"]

"""The calibration answer table: per method, ``T_CL`` as a robot's configuration wants it.

One function builds the table that ``hybridnav calibrate`` prints and that the
calibration section of the report opens with, so the console and the report
cannot disagree: translation (mm) and roll/pitch/yaw (deg) of ``T_CL`` (laser
points into the camera frame) with their one-sigma values, the views used and the
residual RMS.  The numbers come from ``datasets.pose_readout``.  One column per
method (chosen first) and one row per quantity keeps it inside an 80-column
terminal with four methods.
"""

from __future__ import annotations

from dataclasses import dataclass

from hybridnav.datasets.pose_readout import pose_readout
from hybridnav.reports.calibration import Estimate

QUANTITIES = (
    "x (mm)",
    "y (mm)",
    "z (mm)",
    "roll (°)",
    "pitch (°)",
    "yaw (°)",
    "views used",
    "laser RMS (mm)",
    "reprojection RMS (px)",
)
CAPTION = (
    "The estimate T_CL (maps laser points into the camera frame): translation and URDF/tf2 "
    "fixed-axis roll, pitch, yaw (R = Rz(yaw)·Ry(pitch)·Rx(roll)) ± one sigma from the "
    "method's covariance (near pitch ±90° roll and yaw share one rotation and their σ grow); "
    "calibration.yaml and its exports hold the chosen method's."
)


@dataclass(frozen=True)
class AnswerTable:
    """Header (``"T_CL"`` then one column per method) and rows in ``QUANTITIES`` order."""

    header: tuple[str, ...]
    rows: tuple[tuple[str, ...], ...]


def _with_sigma(value: float, sigma: float | None, digits: int) -> str:
    if sigma is None:
        return f"{value:.{digits}f}"
    return f"{value:.{digits}f} ± {sigma:.{digits}f}"


def _opt(value: object, digits: int, scale: float = 1.0) -> str:
    if value is None:
        return "–"
    return f"{scale * float(value):.{digits}f}"  # type: ignore[arg-type]


def _column(est: Estimate) -> list[str]:
    r = pose_readout(est.T_C_L, est.covariance)
    st = r.sigma_translation_mm or (None, None, None)
    sr = r.sigma_rpy_deg or (None, None, None)
    views = est.info.get("views") or {}
    residuals = est.info.get("residuals") or {}
    used, total = views.get("used"), views.get("total")
    return [
        *(_with_sigma(v, s, 1) for v, s in zip(r.translation_mm, st, strict=True)),
        *(_with_sigma(v, s, 3) for v, s in zip(r.rpy_deg, sr, strict=True)),
        f"{used}/{total}" if used is not None else "–",
        _opt(residuals.get("laser_rms_m"), 2, 1000.0),
        _opt(residuals.get("reprojection_rms_px"), 3),
    ]


def answer_table(estimates: list[Estimate]) -> AnswerTable:
    """The table of ``estimates`` (``reports.calibration.read_estimates`` order)."""
    columns = [_column(est) for est in estimates]
    header = ("T_CL", *(e.method + (" (chosen)" if e.chosen else "") for e in estimates))
    rows = tuple((name, *(col[k] for col in columns)) for k, name in enumerate(QUANTITIES))
    return AnswerTable(header, rows)

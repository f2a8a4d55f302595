"""What a calibration method returns, and the view bookkeeping every method shares."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from hybridnav.datasets.errors import CalibrationError
from hybridnav.stages.calibrate.observations import View


@dataclass(frozen=True)
class ViewOutcome:
    """How one method used one view."""

    accepted: bool
    reason: str = ""
    """Why the view was not used (empty when accepted)."""
    residual: float | None = None
    """The method's residual of the view (pixels for paper/hoang, whitened RMS for joint,
    metres for checkerboard)."""


@dataclass(frozen=True)
class MethodResult:
    """One method's estimate of ``T_CL`` with its uncertainty and how it used the views."""

    method: str
    T_C_L: np.ndarray
    covariance: np.ndarray
    """6×6, GTSAM Pose3 tangent order (rotation rad, translation m), right perturbation."""
    outcomes: dict[int, ViewOutcome]
    """By view timestamp."""
    laser_rms_m: float | None
    """RMS distance of the used laser points to their plates through the estimate."""
    reprojection_rms_px: float | None
    """RMS image residual of the correspondences (paper, hoang) or target points (joint)."""
    warnings: tuple[str, ...] = ()
    features: dict[int, dict[str, float | str]] = field(default_factory=dict)
    """Per view: p23, p34, p34_line, pB3, alpha_root (paper and hoang)."""
    edge_offset: tuple[float, float] | None = None
    """Joint: the session's edge offset and its σ (angle increments, outward from the
    plates), when estimated."""
    bootstrap: dict[str, Any] | None = None
    """Joint: the spread of ``T_CL`` over view resamples (``view_bootstrap.py``)."""
    honest_sigma: Any = None
    """Joint: formal σ beside the bootstrap's and the one reported (``HonestSigma``)."""
    observability: dict | None = None
    """What the views determined and what a prior held, per direction (checkerboard,
    ``observability.Observability.as_dict``)."""

    @property
    def used(self) -> int:
        return sum(o.accepted for o in self.outcomes.values())


def require_views(
    method: str, views: list[View], outcomes: dict[int, ViewOutcome], minimum: int
) -> None:
    """Raise ``CalibrationError`` when fewer than ``minimum`` views remain, naming why."""
    used = [v for v in views if outcomes.get(v.t_ns, ViewOutcome(False)).accepted]
    if len(used) >= minimum:
        return
    reasons: dict[str, int] = {}
    for v in views:
        o = outcomes.get(v.t_ns)
        if o is None or not o.accepted:
            why = o.reason if o is not None and o.reason else (v.reason or "not used")
            reasons[why] = reasons.get(why, 0) + 1
    detail = "; ".join(f"{n}× {why}" for why, n in sorted(reasons.items(), key=lambda kv: -kv[1]))
    raise CalibrationError(
        f"{method}: {len(used)} valid view(s) of {len(views)}, at least {minimum} needed; "
        f"rejected: {detail or 'none'}"
    )


def initial_outcomes(views: list[View]) -> dict[int, ViewOutcome]:
    """Every view's outcome before a method looks at it: the valid-view rule's verdict."""
    return {
        v.t_ns: ViewOutcome(True) if v.valid else ViewOutcome(False, v.reason or "invalid view")
        for v in views
    }


def robust_outliers(values: np.ndarray, threshold: float, floor: float) -> np.ndarray:
    """Mask of values whose robust z-score (median, 1.4826·MAD) exceeds ``threshold``.

    Values below ``floor`` (a residual no one would call bad) are never outliers.
    """
    values = np.asarray(values, dtype=float)
    if len(values) < 3:
        return np.zeros(len(values), dtype=bool)
    med = float(np.median(values))
    mad = 1.4826 * float(np.median(np.abs(values - med)))
    scale = max(mad, 0.1 * med, 1e-12)
    return ((values - med) / scale > threshold) & (values > floor)

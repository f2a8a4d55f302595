"""The reported uncertainty of ``T_CL``: the formal covariance checked against a view bootstrap.

The formal covariance (joint: ``(JᵀJ)⁻¹`` with the session's edge offset
marginalised out) is honest only as far as the noise model is: errors that
differ from view to view and that no model term names (an edge misread next
to clutter, a bent board, range biases by surface) widen the spread of the
estimate over resampled views but not ``(JᵀJ)⁻¹``.  Each tangent component's
σ is therefore compared with the bootstrap's robust spread (1.4826·MAD over
resamples of the accepted views, which a few unlucky resamples do not
dominate); where the bootstrap is larger by more than its own sampling noise
(``DISAGREE``), the covariance is scaled along that component so that the
larger is reported, and a warning says which and why.  Decision record:
``docs/decisions/22-honest-sigma.md``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from hybridnav.stages.calibrate.results import MethodResult

DISAGREE = 1.3
"""Bootstrap σ over formal σ above which the two disagree: the relative sampling error of a
robust spread from 20–30 resamples is about 20 %, so smaller ratios are noise."""
MIN_RESAMPLES = 10
"""Fewer successful resamples than this check nothing."""
COMPONENTS = ("rotation about x", "rotation about y", "rotation about z",
              "translation along x", "translation along y", "translation along z")  # fmt: skip


@dataclass(frozen=True)
class HonestSigma:
    """The formal and bootstrap σ of every tangent component, and what was reported."""

    formal: np.ndarray
    """(6,) σ from the method's covariance (rad, m)."""
    bootstrap: np.ndarray | None
    """(6,) robust bootstrap σ (rad, m), ``None`` without enough resamples."""
    reported: np.ndarray
    """(6,) σ of the reported covariance."""
    raised: tuple[str, ...]
    """Components whose σ the bootstrap raised."""

    def as_dict(self) -> dict[str, Any]:
        def split(v: np.ndarray | None) -> dict[str, list[float]] | None:
            if v is None:
                return None
            return {
                "rotation_deg": np.degrees(v[:3]).tolist(),
                "translation_mm": (1000.0 * v[3:]).tolist(),
            }

        ratio = None if self.bootstrap is None else (self.bootstrap / self.formal).tolist()
        return {
            "formal": split(self.formal),
            "bootstrap": split(self.bootstrap),
            "reported": split(self.reported),
            "bootstrap_over_formal": ratio,
            "raised": list(self.raised),
            "disagree_ratio": DISAGREE,
        }


def reconcile(result: MethodResult, spread: dict[str, Any]) -> tuple[MethodResult, HonestSigma]:
    """``result`` with its covariance raised where the view bootstrap ``spread`` is larger."""
    formal = np.sqrt(np.maximum(np.diag(result.covariance), 1e-300))
    done = spread.get("resamples", 0) - spread.get("failed", 0)
    if "rotation_robust_std_deg" not in spread or done < MIN_RESAMPLES:
        return result, HonestSigma(formal, None, formal, ())
    boot = np.concatenate(
        [
            np.radians(spread["rotation_robust_std_deg"]),
            np.asarray(spread["translation_robust_std_mm"]) / 1000.0,
        ]
    )
    scale = np.where(boot > DISAGREE * formal, boot / formal, 1.0)
    raised = tuple(COMPONENTS[i] for i in np.flatnonzero(scale > 1.0))
    if not raised:
        return result, HonestSigma(formal, boot, formal, ())
    cov = result.covariance * np.outer(scale, scale)
    units = [(math.degrees(1.0), "°")] * 3 + [(1000.0, " mm")] * 3
    notes = []
    for i in np.flatnonzero(scale > 1.0):
        k, unit = units[i]
        notes.append(
            f"σ of {COMPONENTS[i]} raised from {formal[i] * k:.3g} to {boot[i] * k:.3g}{unit} "
            "by the view bootstrap: the views disagree more than the noise model says "
            "(errors that vary from view to view, which the covariance does not model)"
        )
    reported = np.sqrt(np.diag(cov))
    out = replace(result, covariance=cov, warnings=(*result.warnings, *notes))
    return out, HonestSigma(formal, boot, reported, raised)

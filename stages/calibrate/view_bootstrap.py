"""A linearised view bootstrap of the joint refinement: the spread of ``T_CL`` over resampled views.

Re-solving the whole problem for every resample costs a joint solve each (seconds
on a loaded machine, minutes on a real recording).  Around the solution the
problem is nearly linear, so each resample is one weighted Gauss-Newton step
from it instead: the rows of view i weigh its multiplicity c_i in the resample
(``δ = −(Jᵀ C J)⁺ Jᵀ C r``, r the robust-weighted whitened residuals, J their
Jacobian at the solution), which is the one-step bootstrap of an M-estimator.
The tangent of ``T_CL`` in δ over the resamples gives the spread; views absent
from a resample leave their own pose unconstrained, which the pseudo-inverse
leaves at zero without touching ``T_CL``.
"""

from __future__ import annotations

from typing import Any

import numpy as np


def linear_view_bootstrap(
    J: np.ndarray,
    r: np.ndarray,
    row_view: np.ndarray,
    n_views: int,
    resamples: int,
    rng: np.random.Generator,
) -> dict[str, Any]:
    """Spread of the first six unknowns (``T_CL``'s tangent) over view resamples.

    Args:
        J: (rows, unknowns) Jacobian of the weighted residuals at the solution.
        r: (rows,) weighted residuals at the solution.
        row_view: (rows,) view of each row; −1 for rows of no view (priors), always kept.
        n_views: views in the problem.
        resamples: bootstrap resamples.
        rng: the resampling's generator.
    """
    deltas = []
    for _ in range(resamples):
        counts = np.bincount(rng.integers(0, n_views, n_views), minlength=n_views)
        w = np.where(row_view >= 0, counts[np.maximum(row_view, 0)], 1.0).astype(float)
        keep = w > 0
        sw = np.sqrt(w[keep])
        Jw = J[keep] * sw[:, None]
        delta = np.linalg.lstsq(Jw, -r[keep] * sw, rcond=None)[0]
        deltas.append(delta[:6])
    return {
        "method": "joint",
        "kind": "linearised (one Gauss-Newton step per resample of the views)",
        "resamples": resamples,
        "failed": 0,
        **spread_of(np.array(deltas)),
    }


def spread_of(d: np.ndarray) -> dict[str, Any]:
    """Standard and robust (MAD) spread of (n, 6) tangent deltas of ``T_CL`` resamples:
    rotation in degrees, translation in millimetres, and of the translation's norm."""
    std = d.std(axis=0, ddof=1) if len(d) > 1 else np.zeros(6)
    mad = 1.4826 * np.median(np.abs(d - np.median(d, axis=0)), axis=0)
    return {
        "rotation_std_deg": np.degrees(std[:3]).tolist(),
        "translation_std_mm": (1000.0 * std[3:]).tolist(),
        "rotation_robust_std_deg": np.degrees(mad[:3]).tolist(),
        "translation_robust_std_mm": (1000.0 * mad[3:]).tolist(),
        "translation_norm_spread_mm": float(
            1000.0 * np.std(np.linalg.norm(d[:, 3:], axis=1), ddof=1)
        )
        if len(d) > 1
        else 0.0,
    }

"""The plane constraint of Zhang and Pless (2004) on a chessboard, well-posed on any motion.

Each view's corners give the board's plane in the camera, ``n·X = d``; the
laser points on the board must lie on it: ``n·(R p + t) = d`` for every
``p = (x, y, 0)`` in L.  The residual of every board beam is its measured
range against the range at which its ray meets the board's plane, with a
robust loss (Huber, by reweighting) and a global laser range scale.

Zhang and Pless start from a closed form linear in ``[r1 r2 t]``, which is
rank-deficient whenever the boards only turn about one axis — the usual
session on a mobile robot — and then returns a meaningless start that
poisons everything after it.  Here the start is a level-laser hypothesis
chosen by consensus across views (``board_consensus.py``) and the solve is
restricted to the directions the views determine; the others are held by a
prior and reported as such (``observability.py``,
docs/decisions/27-observability-priors.md).
"""

from __future__ import annotations

import math

import numpy as np
from hybridnav.stages.calibrate.board_consensus import start_from_views
from hybridnav.stages.calibrate.board_fit import fit_views
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.joint import weak_directions
from hybridnav.stages.calibrate.observability import ObservableSolution
from hybridnav.stages.calibrate.observations import View
from hybridnav.stages.calibrate.results import (
    MethodResult,
    ViewOutcome,
    initial_outcomes,
    require_views,
    robust_outliers,
)

OUTLIER_ROUNDS = 2


def calibrate_checkerboard(
    views: list[View],
    K: np.ndarray,
    start: np.ndarray | None,
    config: CalibrateConfig,
    nominal: np.ndarray | None = None,
) -> MethodResult:
    """``T_CL`` from the board planes of every valid view (Zhang & Pless 2004).

    ``start``: a first estimate (``None``: a consensus over the views' segments);
    ``nominal``: the mounting drawing's ``T_CL``, the prior of what the views leave open.
    """
    outcomes = initial_outcomes(views)
    require_views("checkerboard", views, outcomes, max(config.min_views, 3))
    used = [v for v in views if outcomes[v.t_ns].accepted]
    T = (
        start
        if start is not None
        else (nominal if nominal is not None else start_from_views(used, config))
    )
    for round_ in range(OUTLIER_ROUNDS + 1):
        used = [v for v in views if outcomes[v.t_ns].accepted]
        sol, _ = fit_views(used, T, nominal, config)
        T = sol.T_C_L
        res_m, idx = sol.residuals_m, sol.view
        rms = np.sqrt(np.bincount(idx, weights=res_m**2) / np.maximum(np.bincount(idx), 1))
        bad = robust_outliers(rms, config.outlier_sigma, floor=0.02)
        if round_ == OUTLIER_ROUNDS or not np.any(bad):
            for v, e in zip(used, rms, strict=True):
                outcomes[v.t_ns] = ViewOutcome(True, "", float(e))
            break
        for v, e, b in zip(used, rms, bad, strict=True):
            if b:
                outcomes[v.t_ns] = ViewOutcome(
                    False, f"outlier: laser-to-board residual {1000 * e:.0f} mm", float(e)
                )
        require_views("checkerboard", views, outcomes, max(config.min_views, 3))
    return method_result(sol, outcomes, config)


def method_result(
    sol: ObservableSolution, outcomes: dict[int, ViewOutcome], config: CalibrateConfig
) -> MethodResult:
    """The checkerboard's ``MethodResult``: its warnings name what the prior held."""
    warnings = sol.analysis.warnings()
    held = bool(sol.analysis.unobservable)
    if not held:
        warnings = weak_directions(sol.covariance, config) + warnings
    return MethodResult(
        method="checkerboard",
        T_C_L=sol.T_C_L,
        covariance=sol.covariance,
        outcomes=outcomes,
        laser_rms_m=float(math.sqrt(np.mean(sol.residuals_m**2))),
        reprojection_rms_px=None,
        warnings=tuple(warnings),
        observability=sol.analysis.as_dict(),
    )

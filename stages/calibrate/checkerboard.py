"""The plane constraint of Zhang and Pless (2004) on a chessboard.

Each view's corners give the board's plane in the camera, ``n·X = d``; the
laser points on the board must lie on it: ``n·(R p + t) = d`` for every
``p = (x, y, 0)`` in L.  Written with ``H = [r1 r2 t]`` this is linear in the
nine entries of H (``(n ⊗ (x, y, 1)) · vec H = d``), the closed-form start;
R is the rotation nearest ``[r1, r2, r1 × r2]``.  The nonlinear refinement
then minimises the range residual of every board beam — measured range
against the range at which the beam's ray meets the board's plane — with a
robust loss (Huber, by reweighting).  Each line on a plane constrains two of
the six unknowns, so at least three views with differently tilted boards are
needed, five for the linear start.
"""

from __future__ import annotations

import math

import numpy as np
from hybridnav.datasets.errors import CalibrationError
from hybridnav.datasets.geometry import make_T
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.joint import robust_weights, weak_directions
from hybridnav.stages.calibrate.observations import View
from hybridnav.stages.calibrate.posemath import information_inverse, numeric_jacobian, retract
from hybridnav.stages.calibrate.results import (
    MethodResult,
    ViewOutcome,
    initial_outcomes,
    require_views,
    robust_outliers,
)
from scipy.optimize import least_squares

MIN_LINEAR_VIEWS = 5
OUTLIER_ROUNDS = 2


def board_plane_C(view: View) -> tuple[np.ndarray, float]:
    """The board's plane ``n·X = d`` in the camera (n the board normal x_O, d > 0 or < 0)."""
    assert view.target is not None
    T = view.target.T_C_O
    n = T[:3, 0]
    return n, float(n @ T[:3, 3])


def _stack(views: list[View]):
    n_, d_, dirs, r, sig, idx = [], [], [], [], [], []
    for i, v in enumerate(views):
        assert v.laser is not None
        seg = v.laser.segments["board"]
        n, d = board_plane_C(v)
        m = len(seg.angles)
        n_.append(np.tile(n, (m, 1)))
        d_.append(np.full(m, d))
        dirs.append(np.column_stack([np.cos(seg.angles), np.sin(seg.angles), np.zeros(m)]))
        r.append(seg.ranges)
        sig.append(seg.sigma)
        idx.append(np.full(m, i))
    return (np.concatenate(a) for a in (n_, d_, dirs, r, sig, idx))


def linear_start(views: list[View]) -> np.ndarray:
    """Zhang–Pless closed form: ``T_CL`` from the stacked linear system in ``vec H``."""
    n, d, dirs, r, _sig, idx = _stack(views)
    q = np.column_stack([dirs[:, 0] * r, dirs[:, 1] * r, np.ones(len(r))])
    A = (n[:, :, None] * q[:, None, :]).reshape(len(r), 9)
    counts = np.bincount(idx)
    w = 1.0 / np.sqrt(counts[idx])  # every view weighs the same, however many beams it has
    h, *_ = np.linalg.lstsq(A * w[:, None], d * w, rcond=None)
    H = h.reshape(3, 3)
    r1, r2, t = H[:, 0], H[:, 1], H[:, 2]
    M = np.column_stack([r1, r2, np.cross(r1, r2)])
    U, _, Vt = np.linalg.svd(M)
    R = U @ np.diag([1.0, 1.0, np.sign(np.linalg.det(U @ Vt))]) @ Vt
    scale = 0.5 * (np.linalg.norm(r1) + np.linalg.norm(r2))
    return make_T(R, t / max(scale, 1e-9))


def _range_residuals(T0: np.ndarray, n, d, dirs, r, sig):
    def fun(delta: np.ndarray) -> np.ndarray:
        T = retract(T0, delta)
        u = dirs @ T[:3, :3].T
        with np.errstate(divide="ignore", invalid="ignore"):
            r_pred = (d - np.sum(n * T[:3, 3], axis=1)) / np.sum(n * u, axis=1)
        return np.nan_to_num((r - r_pred) / sig, nan=1e3, posinf=1e3, neginf=-1e3)

    return fun


def refine(views: list[View], T0: np.ndarray, config: CalibrateConfig):
    """Robust point-to-plane (range) refinement; T, covariance, per-point residuals (m), index."""
    n, d, dirs, r, sig, idx = _stack(views)
    T = T0
    w = np.ones(len(r))
    for _ in range(5):
        fun = _range_residuals(T, n, d, dirs, r, sig)
        sol = least_squares(lambda x, w_=w, f=fun: f(x) * w_, np.zeros(6), x_scale="jac")
        T = retract(T, sol.x)
        res = _range_residuals(T, n, d, dirs, r, sig)(np.zeros(6))
        w_new = robust_weights(res, config.joint.loss, config.joint.loss_scale)
        if np.max(np.abs(w_new - w)) < 1e-3:
            break
        w = w_new
    fun = _range_residuals(T, n, d, dirs, r, sig)
    res = fun(np.zeros(6))
    J = numeric_jacobian(lambda x: fun(x) * w, 6)
    s2 = float(np.sum((res * w) ** 2) / max(len(res) - 6, 1))
    cov = information_inverse(J.T @ J) * max(1.0, s2)
    return T, cov, res * sig, idx


def calibrate_checkerboard(
    views: list[View], K: np.ndarray, guess: np.ndarray | None, config: CalibrateConfig
) -> MethodResult:
    """``T_CL`` from the board planes of every valid view (Zhang & Pless 2004)."""
    outcomes = initial_outcomes(views)
    require_views("checkerboard", views, outcomes, max(config.min_views, 3))
    used = [v for v in views if outcomes[v.t_ns].accepted]
    if guess is None:
        if len(used) < MIN_LINEAR_VIEWS:
            raise CalibrationError(
                f"checkerboard: the closed-form start needs {MIN_LINEAR_VIEWS} valid views, "
                f"found {len(used)}, and no nominal T_BS was given as a start"
            )
        guess = linear_start(used)
    T = guess
    for round_ in range(OUTLIER_ROUNDS + 1):
        used = [v for v in views if outcomes[v.t_ns].accepted]
        T, cov, res_m, idx = refine(used, T, config)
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
    laser_rms = float(math.sqrt(np.mean(res_m**2)))
    return MethodResult(
        method="checkerboard",
        T_C_L=T,
        covariance=cov,
        outcomes=outcomes,
        laser_rms_m=laser_rms,
        reprojection_rms_px=None,
        warnings=tuple(weak_directions(cov, config)),
    )

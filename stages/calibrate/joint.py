"""Joint refinement: ``T_CL`` and every view's plate pose from all constraints at once.

Unknowns: ``T_CL`` and one ``T_C_O`` per view (6 + 6·N), each as a right
perturbation of its start (``posemath.retract``).  Residuals, all whitened by
their own noise (``jointdata``): target points reprojected into the image,
laser ranges cut by the plate planes, and the bearings at which the scan
crosses the plate edges — the edges are what pin the laser's out-of-plane
axis, which plates alone leave weak.  ``scipy.optimize.least_squares`` with
a robust loss solves it; its finite-difference Jacobian is grouped by the
problem's sparsity (each residual depends on ``T_CL`` and one view).

The covariance of ``T_CL`` is the ``T_CL`` block of ``(JᵀJ)⁻¹`` at the
solution, times the residual variance factor when that exceeds one (the noise
model is then too optimistic); directions whose σ exceed the configured
limits are reported as poorly constrained, by name.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.honest_sigma import reconcile
from hybridnav.stages.calibrate.jointdata import JointData, build
from hybridnav.stages.calibrate.observations import View
from hybridnav.stages.calibrate.posemath import information_inverse, retract
from hybridnav.stages.calibrate.results import (
    MethodResult,
    ViewOutcome,
    initial_outcomes,
    require_views,
    robust_outliers,
)
from hybridnav.stages.calibrate.view_bootstrap import linear_view_bootstrap
from scipy.optimize import least_squares
from scipy.sparse import coo_matrix
from scipy.spatial.transform import Rotation

AXES = ("x", "y", "z")
IRLS_ROUNDS = 5
OUTLIER_ROUNDS = 2
EDGE_OUTLIER_SIGMA = 6.0
"""A view whose edge bearing misses by more than this many sigma has a misread edge
(the scan line left the plate through another edge, an occluder at the edge)."""


def _poses(x: np.ndarray, T0_CL: np.ndarray, T0_v: np.ndarray):
    x = x[: 6 + 6 * len(T0_v)]  # the edge offset, when estimated, comes last
    d = x[:6]
    R_CL = T0_CL[:3, :3] @ Rotation.from_rotvec(d[:3]).as_matrix()
    t_CL = T0_CL[:3, 3] + T0_CL[:3, :3] @ d[3:]
    dv = x[6:].reshape(-1, 6)
    R0 = T0_v[:, :3, :3]
    R_v = R0 @ Rotation.from_rotvec(dv[:, :3]).as_matrix()
    t_v = T0_v[:, :3, 3] + np.einsum("nij,nj->ni", R0, dv[:, 3:])
    return R_CL, t_CL, R_v, t_v


def residuals(
    x: np.ndarray,
    data: JointData,
    T0_CL: np.ndarray,
    K: np.ndarray,
    offset_sigma: float | None = None,
) -> np.ndarray:
    """Whitened residuals: target points (2 each), plate ranges, edge bearings, and with
    ``offset_sigma`` (angle increments) the prior of the session's edge offset ``x[-1]``."""
    R_CL, t_CL, R_v, t_v = _poses(x, T0_CL, data.T0_C_O)
    # Target points in the image.
    i = data.tgt_view
    p = np.einsum("nij,nj->ni", R_v[i], data.tgt_O) + t_v[i]
    uv = p[:, :2] / p[:, 2:3] @ K[:2, :2].T + K[:2, 2]
    r_tgt = ((uv - data.tgt_px) / data.tgt_sigma).ravel()
    # Laser pose in each view's stand frame: T_O_L = T_C_O⁻¹ T_CL.
    R_OL = np.einsum("nji,jk->nik", R_v, R_CL)
    t_OL = np.einsum("nji,nj->ni", R_v, t_CL - t_v)
    j = data.pl_view
    u = np.einsum("nij,nj->ni", R_OL[j], data.pl_dir)
    o = t_OL[j]
    with np.errstate(divide="ignore", invalid="ignore"):
        r_pred = (data.pl_x0 - o[:, 0]) / u[:, 0]
    r_pl = np.nan_to_num((data.pl_r - r_pred) / data.pl_sigma, nan=1e3, posinf=1e3, neginf=-1e3)
    # Edge bearings: the edge line cut by the scan plane z_L = 0.
    k = data.ed_view
    R_LO = np.transpose(R_OL[k], (0, 2, 1))
    P = np.einsum("nij,nj->ni", R_LO, data.ed_P0 - t_OL[k])
    D = np.einsum("nij,nj->ni", R_LO, data.ed_D)
    with np.errstate(divide="ignore", invalid="ignore"):
        s = -P[:, 2] / D[:, 2]
    X = P + s[:, None] * D
    th = np.arctan2(X[:, 1], X[:, 0])
    measured = data.ed_theta
    if offset_sigma is not None:
        measured = measured - data.ed_outward * x[-1]  # x[-1]: how far out edges read
    d_th = (th - measured + np.pi) % (2.0 * np.pi) - np.pi
    r_ed = np.nan_to_num(d_th / data.ed_sigma, nan=1e3)
    if offset_sigma is None:
        return np.concatenate([r_tgt, r_pl, r_ed])
    return np.concatenate([r_tgt, r_pl, r_ed, [x[-1] / offset_sigma]])


def _sparsity(data: JointData, offset: bool) -> coo_matrix:
    """Which unknowns each residual depends on: its view's pose, T_CL for laser residuals,
    and the edge offset (last unknown) for edge bearings and the offset's prior."""
    row_views = [np.repeat(data.tgt_view, 2), data.pl_view, data.ed_view]
    rows, cols, start = [], [], 0
    n_x = 6 + 6 * data.n_views
    for kind, views in enumerate(row_views):
        r = start + np.arange(len(views))
        for c in range(6):
            rows.append(r)
            cols.append(6 + 6 * views + c)
            if kind > 0:
                rows.append(r)
                cols.append(np.full(len(views), c))
        if kind == 2 and offset:
            rows.append(r)
            cols.append(np.full(len(views), n_x))
        start += len(views)
    if offset:
        rows.append(np.array([start]))
        cols.append(np.array([n_x]))
        start, n_x = start + 1, n_x + 1
    rows_a, cols_a = np.concatenate(rows), np.concatenate(cols)
    return coo_matrix((np.ones(len(rows_a)), (rows_a, cols_a)), shape=(start, n_x))


def view_rms(res: np.ndarray, data: JointData) -> np.ndarray:
    """RMS whitened residual of each view (the offset's prior, if any, is no view's)."""
    idx = np.concatenate([np.repeat(data.tgt_view, 2), data.pl_view, data.ed_view])
    res = res[: len(idx)]
    sq = np.bincount(idx, weights=res**2, minlength=data.n_views)
    cnt = np.bincount(idx, minlength=data.n_views)
    return np.sqrt(sq / np.maximum(cnt, 1))


def robust_weights(res: np.ndarray, loss: str, scale: float) -> np.ndarray:
    """IRLS weights ``√(ρ'(r²))`` of a robust loss on whitened residuals (1 = full weight)."""
    z = (res / scale) ** 2
    if loss == "linear":
        return np.ones_like(res)
    if loss == "huber":
        rho1 = np.where(z <= 1.0, 1.0, 1.0 / np.sqrt(np.maximum(z, 1e-300)))
    elif loss == "soft_l1":
        rho1 = 1.0 / np.sqrt(1.0 + z)
    else:
        rho1 = 1.0 / (1.0 + z)
    return np.sqrt(rho1)


@dataclass(frozen=True)
class JointSolution:
    """The least-squares solution of one round."""

    T_C_L: np.ndarray
    T_C_O: np.ndarray
    """(N, 4, 4) plate poses."""
    covariance: np.ndarray
    """6×6 of T_CL, the edge offset marginalised out."""
    residuals: np.ndarray
    """Whitened, without the offset's prior."""
    variance_factor: float
    edge_offset: tuple[float, float] | None
    """(offset, σ) in angle increments: how far outward from their plates the laser reads
    edges (a first echo: positive), when estimated."""
    jacobian: np.ndarray
    """Of the robust-weighted residuals (prior row included) at the solution."""
    weighted: np.ndarray
    """The robust-weighted whitened residuals (prior row included) at the solution."""


def offset_prior(data: JointData, config: CalibrateConfig) -> float | None:
    """Prior σ (angle increments) of the session's edge offset, or ``None`` when not
    estimated: switched off, no edge bearing to estimate it from, or an edge model that
    reads the edge's position from mixed returns (the fraction measures it; an offset
    there only trades against the laser's z axis, ``docs/decisions/22-edge-model-from-data.md``)."""
    if (
        not config.joint.edge_offset
        or len(data.ed_view) == 0
        or config.laser_settings.edge_model != "interval"
    ):
        return None
    return config.joint.edge_offset_prior * config.laser_settings.beam_footprint


def solve(data: JointData, T0_CL: np.ndarray, K: np.ndarray, config: CalibrateConfig):
    """Least squares of every view's constraints (``JointSolution``).

    The robust loss is applied by iteratively reweighted least squares around
    plain Gauss-Newton solves, which converge in a few iterations where
    SciPy's own robust loss crawls on this problem.
    """
    prior = offset_prior(data, config)
    x = np.zeros(6 + 6 * data.n_views + (prior is not None))
    sparsity = _sparsity(data, prior is not None)

    def f(x_: np.ndarray) -> np.ndarray:
        return residuals(x_, data, T0_CL, K, prior)

    w = np.ones(len(f(x)))
    sol = None
    for _ in range(IRLS_ROUNDS):
        sol = least_squares(
            lambda x_, w_=w: f(x_) * w_,
            x,
            jac_sparsity=sparsity,
            x_scale="jac",
            max_nfev=100,
        )
        x = sol.x
        w_new = robust_weights(f(x), config.joint.loss, config.joint.loss_scale)
        if prior is not None:
            w_new[-1] = 1.0  # the prior is not an outlier
        if np.max(np.abs(w_new - w)) < 1e-3:
            break
        w = w_new
    assert sol is not None
    J = sol.jac.toarray() if hasattr(sol.jac, "toarray") else np.asarray(sol.jac)
    res = f(x)
    n_obs = len(res) - (prior is not None)
    dof = max(n_obs - (6 + 6 * data.n_views), 1)
    s2 = float(np.sum((res[:n_obs] * w[:n_obs]) ** 2) / dof)
    cov_full = information_inverse(J.T @ J) * max(1.0, s2)
    T_CL = retract(T0_CL, x[:6])
    T_v = np.array([retract(T, x[6 + 6 * i : 12 + 6 * i]) for i, T in enumerate(data.T0_C_O)])
    offset = None
    if prior is not None:
        offset = (float(x[-1]), float(math.sqrt(max(cov_full[-1, -1], 0.0))))
    return JointSolution(T_CL, T_v, cov_full[:6, :6], res[:n_obs], s2, offset, J, res * w)


def weak_directions(cov: np.ndarray, config: CalibrateConfig) -> list[str]:
    """Names of the poorly constrained directions of ``T_CL`` (laser frame axes)."""
    out = []
    for block, what, limit, unit, scale in (
        (
            cov[:3, :3],
            "rotation about",
            math.radians(config.joint.warn_rotation_sigma_deg),
            "deg",
            math.degrees(1.0),
        ),
        (
            cov[3:, 3:],
            "translation along",
            config.joint.warn_translation_sigma_mm / 1000.0,
            "mm",
            1000.0,
        ),
    ):
        w, V = np.linalg.eigh(block)
        for val, vec in zip(w, V.T, strict=True):
            sigma = math.sqrt(max(val, 0.0))
            if sigma <= limit:
                continue
            axis = int(np.argmax(np.abs(vec)))
            mix = " + ".join(
                f"{abs(c):.2f}·{a}" for c, a in zip(vec, AXES, strict=True) if abs(c) > 0.2
            )
            out.append(
                f"poorly constrained: {what} the laser's {AXES[axis]} axis ({mix}), "
                f"σ = {sigma * scale:.3g} {unit}; add views that tilt the target differently"
            )
    return out


def calibrate_joint(
    views: list[View],
    stand,
    K: np.ndarray,
    T0_CL: np.ndarray,
    config: CalibrateConfig,
) -> MethodResult:
    """Refine ``T_CL`` from ``T0_CL`` with every constraint of every valid view."""
    outcomes = initial_outcomes(views)
    require_views("joint", views, outcomes, config.min_views)
    T_CL = T0_CL
    for round_ in range(OUTLIER_ROUNDS + 1):
        used = [v for v in views if outcomes[v.t_ns].accepted]
        data = build(
            used,
            stand,
            T_CL,
            config.joint.edges,
            config.joint.board_edges,
            config.joint.ring_sigma_px,
        )
        sol = solve(data, T_CL, K, config)
        T_CL, cov, res, s2 = sol.T_C_L, sol.covariance, sol.residuals, sol.variance_factor
        rms = view_rms(res, data)
        bad = robust_outliers(rms, config.outlier_sigma, floor=3.0)
        reasons = {i: f"outlier: joint residual {rms[i]:.1f} sigma" for i in np.flatnonzero(bad)}
        edge_res = np.abs(res[len(res) - len(data.ed_view) :])
        for k in np.flatnonzero(edge_res > EDGE_OUTLIER_SIGMA):
            i = int(data.ed_view[k])
            reasons.setdefault(
                i, f"outlier: joint edge {data.ed_name[k]} residual {edge_res[k]:.0f} sigma"
            )
        if round_ == OUTLIER_ROUNDS or not reasons:
            for v, r in zip(used, rms, strict=True):
                outcomes[v.t_ns] = ViewOutcome(True, "", float(r))
            break
        for i, why in reasons.items():
            outcomes[used[i].t_ns] = ViewOutcome(False, why, float(rms[i]))
        require_views("joint", views, outcomes, config.min_views)
    n_t = 2 * len(data.tgt_view)
    n_p = len(data.pl_view)
    laser_res = res[n_t : n_t + n_p] * data.pl_sigma
    tgt_res = res[:n_t] * data.tgt_sigma
    warnings = weak_directions(cov, config)
    spread = None
    if config.bootstrap > 0:
        rows = np.concatenate([np.repeat(data.tgt_view, 2), data.pl_view, data.ed_view])
        rows = np.concatenate([rows, np.full(len(sol.weighted) - len(rows), -1)])
        rng = np.random.default_rng([config.seed, 7])
        spread = linear_view_bootstrap(
            sol.jacobian, sol.weighted, rows, data.n_views, config.bootstrap, rng
        )
    if s2 > 4.0:
        warnings.append(
            f"joint: residuals {math.sqrt(s2):.1f}× larger than the noise model; covariance scaled"
        )
    result = MethodResult(
        method="joint",
        T_C_L=T_CL,
        covariance=cov,
        outcomes=outcomes,
        laser_rms_m=float(np.sqrt(np.mean(laser_res**2))) if n_p else None,
        reprojection_rms_px=float(np.sqrt(np.mean(tgt_res**2))) if n_t else None,
        warnings=tuple(warnings),
        edge_offset=sol.edge_offset,
    )
    if spread is None:
        return result
    result, honest = reconcile(result, spread)
    return replace(result, bootstrap=spread, honest_sigma=honest)

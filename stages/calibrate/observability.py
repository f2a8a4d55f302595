"""What the board views determine of ``T_CL``, and the solve of that part alone.

Each board view puts the laser's line on the board's plane, ``n·(R p + t) = d``.
A direction of ``T_CL`` that changes no view's residual is unobservable: when
every board stands upright and turns only about the vertical ``v`` (the usual
session on a mobile robot), ``n ⊥ v`` in every view, so a shift of the laser
along ``v`` (its height above the camera) changes nothing, and tilting the
scan plane (roll, pitch) only to second order.  A free 6-DoF fit then turns
any small systematic error — a range scale — into a large tilt.

So the information of the data (the Gauss–Newton ``JᵀJ`` of the whitened
range residuals, with a global laser range scale as a seventh unknown) is
first compared, direction by direction, with the prior's: in the chart
whitened by the prior's σ, eigen-directions whose data σ is not at least
``observable_ratio`` times smaller than the prior's are *held* at the prior's
value, and the rest are solved from the data alone.  The reported covariance
is the data's in the solved subspace and the prior's in the held one, and
every tangent axis is labelled with where its value came from.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from hybridnav.datasets.errors import CalibrationError
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.joint import robust_weights
from hybridnav.stages.calibrate.posemath import numeric_jacobian, retract
from scipy.optimize import least_squares

ROTATION_NAMES = (
    "laser roll (rotation about its x axis)",
    "laser pitch (rotation about its y axis)",
    "laser yaw (rotation about its z axis)",
)
SCALE = 6
"""Index of the range scale in the 7-vector of unknowns (after the 6 tangent axes)."""


@dataclass(frozen=True)
class BoardBeams:
    """Every board beam of the views used, with its view's board plane in the camera."""

    n: np.ndarray
    """(M, 3) board normal of the beam's view (camera frame)."""
    d: np.ndarray
    """(M,) plane offset ``n·X = d``."""
    dirs: np.ndarray
    """(M, 3) beam direction in L (z = 0)."""
    r: np.ndarray
    """(M,) measured range (m)."""
    sigma: np.ndarray
    """(M,) range 1-sigma (m)."""
    view: np.ndarray
    """(M,) index of the beam's view among the views used."""


@dataclass(frozen=True)
class Prior:
    """The prior on ``T_CL`` and the range scale: mean, σ per axis, and what it is."""

    T_C_L: np.ndarray
    """Mean; the tangent chart of every direction is at this pose (right perturbation)."""
    sigma: np.ndarray
    """(7,) 1-sigma per axis: rotation x, y, z (rad), translation x, y, z (m), range scale."""
    held: np.ndarray
    """(7,) True where the prior is a statement about the rig; False where σ is only the
    scale against which observability is judged (no value may come from it)."""
    what: tuple[str, ...]
    """(7,) what the prior on each axis is, in words."""
    vertical_C: np.ndarray | None = None
    """Up in the camera frame, when known (names translations 'height')."""
    forced: np.ndarray | None = None
    """(7,) axes held whatever the beams say: on boards that all share one vertical, the
    height and the tilt change the residuals only through the noise of the board normals,
    so what the beams seem to tell about them is that noise."""


@dataclass(frozen=True)
class AxisSource:
    """One tangent axis of the result: its name, σ and where its value came from."""

    name: str
    sigma: float
    """1-sigma, in ``unit``."""
    unit: str
    source: str
    """``data`` (the axis lies in the solved subspace), ``prior`` (in the held one) or
    ``data+prior`` (a mixed direction)."""
    prior: str
    """What the prior on this axis is."""
    data_share: float
    """Share of the axis in the solved subspace (1: from the data alone)."""
    sigma_data: float
    """1-sigma the data alone give it, the held directions taken as exact (``sigma``
    adds their prior uncertainty carried through the solve)."""


@dataclass(frozen=True)
class Observability:
    """The analysis before the solve and the split of the result between data and prior."""

    normal_spread_deg: float
    """RMS angle of the board normals out of their best common plane (0: all share one
    axis, e.g. every board upright and turned about the vertical)."""
    condition: float
    """Ratio of largest to smallest eigenvalue of the whitened data information."""
    rank: int
    """Directions (of 7) the data determine."""
    unobservable: tuple[str, ...]
    """Each held eigen-direction, named in the laser's and camera's terms."""
    axes: tuple[AxisSource, ...]
    range_scale: float
    range_scale_sigma: float
    range_scale_source: str
    range_scale_test: str = ""
    """Why the range scale was estimated or held at 1 (the view-level F-test)."""

    def as_dict(self) -> dict[str, Any]:
        return {
            "normal_spread_deg": self.normal_spread_deg,
            "condition": self.condition,
            "rank": self.rank,
            "unobservable": list(self.unobservable),
            "axes": [a.__dict__ for a in self.axes],
            "range_scale": self.range_scale,
            "range_scale_sigma": self.range_scale_sigma,
            "range_scale_source": self.range_scale_source,
            "range_scale_test": self.range_scale_test,
        }

    def warnings(self) -> list[str]:
        """One line per held direction and one for a range scale the data found off 1."""
        out = [f"not determined by the views: {u}" for u in self.unobservable]
        s, ss = self.range_scale, self.range_scale_sigma
        if self.range_scale_source.startswith("data") and abs(s - 1.0) > max(3.0 * ss, 0.005):
            out.append(
                f"range scale: the laser's board ranges are {100.0 * (1.0 / s - 1.0):+.1f} % "
                f"off the camera's board distances (scale {s:.4f} ± {ss:.4f}, estimated, not "
                "absorbed into a rotation): check the laser's range calibration or the "
                "chessboard's square size"
            )
        return out


@dataclass(frozen=True)
class ObservableSolution:
    T_C_L: np.ndarray
    covariance: np.ndarray
    """6×6 (tangent at ``T_C_L``, to first order the prior's chart)."""
    range_scale: float
    residuals_m: np.ndarray
    """(M,) per-beam range residual after the scale (m)."""
    view: np.ndarray
    analysis: Observability

    def view_mean_squares(self) -> np.ndarray:
        """Per view: mean squared range residual (m²), the unit of the view-level tests."""
        n = np.maximum(np.bincount(self.view), 1)
        return np.bincount(self.view, weights=self.residuals_m**2) / n


def normal_spread_deg(normals: np.ndarray) -> tuple[float, np.ndarray]:
    """RMS angle of unit normals out of their best common plane, and that plane's axis."""
    _, s, Vt = np.linalg.svd(np.asarray(normals, dtype=float))
    spread = math.degrees(math.asin(min(1.0, float(s[-1]) / math.sqrt(len(normals)))))
    return spread, Vt[-1]


def _residual_fun(beams: BoardBeams, T0: np.ndarray):
    def fun(x: np.ndarray) -> np.ndarray:
        T = retract(T0, x[:6])
        s = 1.0 + x[SCALE]
        u = beams.dirs @ T[:3, :3].T
        with np.errstate(divide="ignore", invalid="ignore"):
            r_pred = (beams.d - np.sum(beams.n * T[:3, 3], axis=1)) / np.sum(beams.n * u, axis=1)
        res = (s * beams.r - r_pred) / beams.sigma
        return np.nan_to_num(res, nan=1e3, posinf=1e3, neginf=-1e3)

    return fun


def translation_name(T: np.ndarray, axis: int, vertical_C: np.ndarray | None) -> str:
    """A translation axis of the laser named by where it points in the camera."""
    a = T[:3, :3][:, axis]
    up = vertical_C if vertical_C is not None else np.array([0.0, -1.0, 0.0])
    if abs(float(a @ up)) > 0.7:
        return f"laser height above the camera (laser {'xyz'[axis]} axis)"
    k = int(np.argmax(np.abs(a[[0, 2]])))
    where = ("offset to the camera's right", "distance ahead of the camera")[k]
    return f"laser {where} (laser {'xyz'[axis]} axis)"


def _direction_name(vec: np.ndarray, T: np.ndarray, vertical_C: np.ndarray | None) -> str:
    names = [*ROTATION_NAMES, *(translation_name(T, i, vertical_C) for i in range(3))]
    names.append("laser/camera range scale")
    parts = [(abs(c), names[i]) for i, c in enumerate(vec) if abs(c) > 0.3]
    parts.sort(reverse=True)
    return " + ".join(f"{c:.2f}·{n}" for c, n in parts)


def solve_observable(
    beams: BoardBeams,
    prior: Prior,
    normals: np.ndarray,
    config: CalibrateConfig,
    fit_scale: bool,
) -> ObservableSolution:
    """The directions the views determine, solved from them; the rest held by ``prior``.

    Raises:
        CalibrationError: a direction without any prior is not determined by the views.
    """
    settings = config.priors
    n_par = 7
    S = prior.sigma[:n_par].copy()
    if not fit_scale:
        S[SCALE] = 1e-9  # held at exactly 1: the σ of the rest assume the laser's ranges true
    fun0 = _residual_fun(beams, prior.T_C_L)

    def full(x: np.ndarray) -> np.ndarray:
        return np.concatenate([x, np.zeros(7 - len(x))])

    J = numeric_jacobian(lambda x: fun0(full(x)), n_par)
    M = (S[:, None] * (J.T @ J)) * S[None, :]
    forced = np.zeros(n_par, bool) if prior.forced is None else prior.forced[:n_par].copy()
    forced[SCALE] |= not fit_scale
    U_o, U_u, lam = _split(M, prior.held[:n_par], forced, settings.observable_ratio, prior)
    y = np.zeros(U_o.shape[1])
    w = np.ones(len(beams.r))

    def sub(yv: np.ndarray) -> np.ndarray:
        return full(S * (U_o @ yv))

    for _ in range(6):
        sol = least_squares(lambda yv, w_=w: fun0(sub(yv)) * w_, y, x_scale="jac")
        y = sol.x
        res = fun0(sub(y))
        w_new = robust_weights(res, config.joint.loss, config.joint.loss_scale)
        if np.max(np.abs(w_new - w)) < 1e-3:
            break
        w = w_new
    x = sub(y)
    T = retract(prior.T_C_L, x[:6])
    scale = 1.0 + float(x[SCALE])
    res = fun0(x)
    J = numeric_jacobian(lambda e: fun0(x + full(e)) * w, n_par)
    s2 = float(np.sum((res * w) ** 2) / max(len(res) - U_o.shape[1], 1))
    Mw = (S[:, None] * (J.T @ J)) * S[None, :]
    # The held coordinates z keep their (whitened, unit) prior; the solved ones y are the
    # conditional solve given z: y = ŷ − M_yy⁻¹·M_yz·z.  So Cov(y) = M_yy⁻¹ (the data's
    # part) + G·Gᵀ (the held directions' uncertainty carried into y), Cov(z) = I.
    U = np.column_stack([U_o, U_u])
    Mb = U.T @ (Mw / max(1.0, s2)) @ U
    k = U_o.shape[1]
    inv_oo = np.linalg.inv(Mb[:k, :k] + 1e-12 * np.eye(k))
    G = -inv_oo @ Mb[:k, k:]
    data_b = np.zeros((n_par, n_par))
    data_b[:k, :k] = inv_oo
    cov_b = data_b.copy()
    cov_b[:k, :k] += G @ G.T
    cov_b[:k, k:] = G
    cov_b[k:, :k] = G.T
    cov_b[k:, k:] = np.eye(n_par - k)
    cov_w = U @ cov_b @ U.T
    part_data = U @ data_b @ U.T
    cov7 = np.zeros((7, 7))
    cov7[:n_par, :n_par] = S[:, None] * cov_w * S[None, :]
    share = np.ones(7)
    share[:n_par] = np.clip(np.sum(U_o**2, axis=1), 0.0, 1.0)
    sigma_data = np.zeros(7)
    sigma_data[:n_par] = S * np.sqrt(np.maximum(np.diag(part_data), 0.0))
    axes = []
    for i in range(6):
        rot = i < 3
        src = _source(share[i])
        unit = math.degrees(1.0) if rot else 1000.0
        axes.append(
            AxisSource(
                ROTATION_NAMES[i] if rot else translation_name(T, i - 3, prior.vertical_C),
                math.sqrt(cov7[i, i]) * unit,
                "deg" if rot else "mm",
                src,
                prior.what[i],
                float(share[i]),
                float(sigma_data[i]) * unit,
            )
        )
    spread, _ = normal_spread_deg(normals)
    pos = lam[lam > 0]
    analysis = Observability(
        normal_spread_deg=spread,
        condition=float(lam.max() / pos.min()) if len(pos) else math.inf,
        rank=int(U_o.shape[1]),
        unobservable=tuple(
            f"{_direction_name(full(u), T, prior.vertical_C)}: held by the prior "
            f"({_held_by(full(u), prior)})"
            for u in U_u.T
            if fit_scale or abs(u[SCALE]) < 0.9  # a scale held by choice is reported apart
        ),
        axes=tuple(axes),
        range_scale=scale,
        range_scale_sigma=math.sqrt(cov7[SCALE, SCALE]),
        range_scale_source=("held at 1" if not fit_scale else _source(share[SCALE])),
    )
    return ObservableSolution(T, cov7[:6, :6], scale, res * beams.sigma, beams.view, analysis)


def _split(
    M: np.ndarray, held: np.ndarray, forced: np.ndarray, ratio: float, prior: Prior
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Solved and held subspaces (columns, whitened chart) and the eigenvalues judged.

    Axes without a prior must all be determined by the data (else ``CalibrationError``);
    among the axes with one, the held directions are the eigen-directions of their
    marginal data information (the Schur complement, the free axes adapting) below
    ``ratio²``, i.e. data σ above prior σ / ratio.
    """
    n = len(M)
    f, h = np.flatnonzero(~held), np.flatnonzero(held & ~forced)
    M_ff = M[np.ix_(f, f)]
    lam_f, V_f = np.linalg.eigh(M_ff) if len(f) else (np.zeros(0), np.zeros((0, 0)))
    for lv, vec in zip(lam_f, V_f.T, strict=True):
        if lv < ratio**2:
            u = np.zeros(7)
            u[f] = vec
            raise CalibrationError(
                "checkerboard: the views do not determine "
                f"{_direction_name(u, prior.T_C_L, prior.vertical_C)} and nothing holds "
                "it (no nominal T_BS, no calibrate.priors value); add views that move the "
                "board differently"
            )
    schur = M[np.ix_(h, h)]
    if len(f):
        schur = schur - M[np.ix_(h, f)] @ np.linalg.solve(M_ff, M[np.ix_(f, h)])
    lam_h, V_h = np.linalg.eigh(0.5 * (schur + schur.T))
    U_u = np.eye(n)[:, np.flatnonzero(forced)]
    solved = [np.eye(n)[:, f]]
    for lv, vec in zip(lam_h, V_h.T, strict=True):
        u = np.zeros(n)
        u[h] = vec
        if lv < ratio**2:
            U_u = np.column_stack([U_u, u])
        else:
            solved.append(u[:, None])
    return np.column_stack(solved), U_u, np.concatenate([lam_f, lam_h])


def _source(share: float) -> str:
    """Where a value came from, by the share of its variance the data explain."""
    return "data" if share > 0.9 else ("prior" if share < 0.1 else "data+prior")


def _held_by(vec: np.ndarray, prior: Prior) -> str:
    k = int(np.argmax(np.abs(vec)))
    return prior.what[k]

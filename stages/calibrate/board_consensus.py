"""Each view's chessboard segment, chosen jointly across views without a mounting guess.

A view alone cannot tell the board's segment from a wall or a box at a
similar distance (a 360° laser sees many), and a per-view choice by distance
picks the wrong one whenever something flat stands nearer.  But only the
right choices agree on one ``T_CL``: so hypotheses of ``T_CL`` are drawn
from pairs of views (one candidate segment each) and scored by how many
views have a candidate on the board line the hypothesis predicts (RANSAC
over views); the best is refined on its inliers (the observable-subspace
solve of ``observability.py``, which is well-posed however degenerate the
board motion), and the refined estimate makes the final choice per view.

Without ``T_BS`` the hypotheses are level lasers: the scan plane
perpendicular to the vertical ``v``, so that a view's board line fixes the
laser's yaw (its direction) and one linear equation in the horizontal
offset (its distance), and two views a whole hypothesis.  ``v`` is the axis
the board normals share when every board stands upright (the degenerate
session, where the level assumption also becomes the prior of the
unobservable tilt), otherwise the camera's up (−y); the refinement then
frees every direction the views determine.

A view none of whose segments lies on its board plane once the others
agree is rejected with the size of the disagreement: on a real rig, an
image and a scan of two different board poses (a mismatched pair).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np
from hybridnav.datasets.errors import CalibrationError
from hybridnav.datasets.geometry import make_T
from hybridnav.datasets.stands import CheckerboardStand
from hybridnav.stages.calibrate.board_fit import board_plane_C, fit_views, session_vertical
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.observability import ObservableSolution, Prior
from hybridnav.stages.calibrate.observations import LaserObservation, View
from hybridnav.stages.calibrate.placement import placement_for
from hybridnav.stages.calibrate.single_plate import board_candidates, trim_to_board
from hybridnav.stages.calibrate.views import RawView

LO_ROUNDS = 3
"""Refinements of the best hypothesis on its inliers (local optimisation)."""


@dataclass(frozen=True)
class Candidate:
    """One segment of one view that could be the board."""

    view: int
    """Index into the list of views with a target and a scan."""
    obs: LaserObservation
    probe_L: np.ndarray
    """(3, 2) its two ends and middle in the scan plane: what a hypothesis is checked on."""


@dataclass(frozen=True)
class ConsensusResult:
    """The views with their chosen board segments, the estimate and the analysis."""

    views: list[View]
    """Every view; rejected ones carry their reason."""
    solution: ObservableSolution
    prior: Prior


def _level_frame(v_up: np.ndarray, flip: bool) -> np.ndarray:
    """Columns e1 (camera's ahead, levelled), e2, ±v: the laser's axes at zero yaw."""
    ahead = np.array([0.0, 0.0, 1.0]) - v_up[2] * v_up
    e1 = ahead / np.linalg.norm(ahead)
    e2 = np.cross(v_up, e1)
    return np.column_stack([e1, -e2, -v_up]) if flip else np.column_stack([e1, e2, v_up])


def _rz(psi: float) -> np.ndarray:
    c, s = math.cos(psi), math.sin(psi)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _pair_hypothesis(
    B: np.ndarray,
    v_up: np.ndarray,
    planes: list[tuple[np.ndarray, float]],
    cands: list[Candidate],
    h: float,
) -> np.ndarray | None:
    """``T_CL`` of a level laser (axes ``B·Rz(ψ)``) putting two candidate lines on their planes."""
    psis, rows, rhs = [], [], []
    for c in cands:
        n, d = planes[c.view]
        m = B.T @ n  # the normal in the laser's zero-yaw axes; its xy part gives the line
        seg = c.obs.segments["board"]
        u = np.sign(d) * m[:2]
        psis.append(math.atan2(u[1], u[0]) - math.atan2(seg.normal[1], seg.normal[0]))
        rows.append(n)
        rhs.append(d - np.sign(d) * np.linalg.norm(m[:2]) * seg.offset)
    dpsi = math.remainder(psis[0] - psis[1], 2 * math.pi)
    if abs(dpsi) > math.radians(15.0):
        return None
    psi = psis[0] - 0.5 * dpsi
    R = B @ _rz(psi)
    A = np.array(rows)
    e1, e2 = B[:, 0], B[:, 1]
    M = np.column_stack([A @ e1, A @ e2])
    if abs(np.linalg.det(M)) < 0.05:
        return None  # the two boards face the same way: no horizontal position from them
    b = np.array(rhs) - (A @ v_up) * h
    t12 = np.linalg.solve(M, b)
    return make_T(R, t12[0] * e1 + t12[1] * e2 + h * v_up)


def _miss(T: np.ndarray, plane: tuple[np.ndarray, float], probe_L: np.ndarray) -> float:
    """Largest distance (m, in the scan plane) of the probe points from the predicted line."""
    n, d = plane
    m = T[:3, :3].T @ n
    rho = float(np.linalg.norm(m[:2]))
    if rho < 0.1:
        return math.inf  # the board is nearly parallel to the scan plane
    return float(np.max(np.abs(probe_L @ m[:2] - (d - n @ T[:3, 3])))) / rho


def _rms_miss(T: np.ndarray, scale: float, plane: tuple[np.ndarray, float], c: Candidate) -> float:
    """RMS range residual (m) of all the candidate's beams against the board plane: the
    fit's own residual, so that the acceptance compares like with like."""
    n, d = plane
    seg = c.obs.segments["board"]
    u = np.column_stack([np.cos(seg.angles), np.sin(seg.angles), np.zeros(len(seg.angles))])
    with np.errstate(divide="ignore", invalid="ignore"):
        r_pred = (d - n @ T[:3, 3]) / (u @ (T[:3, :3].T @ n))
    res = np.nan_to_num(scale * seg.ranges - r_pred, nan=1e3, posinf=1e3, neginf=1e3)
    return float(np.sqrt(np.mean(res**2)))


def _best_per_view(
    T: np.ndarray, planes, cands: list[Candidate], n_views: int, scale: float | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """Per view: the candidate nearest the predicted line (index into cands) and its miss
    (the probes' largest distance for a hypothesis; with ``scale``, the RMS residual)."""
    best = np.full(n_views, -1)
    miss = np.full(n_views, math.inf)
    for k, c in enumerate(cands):
        if scale is None:
            e = _miss(T, planes[c.view], c.probe_L)
        else:
            e = _rms_miss(T, scale, planes[c.view], c)
        if e < miss[c.view]:
            miss[c.view], best[c.view] = e, k
    return best, miss


def _candidates_of(raw: list[RawView], stand: CheckerboardStand, config: CalibrateConfig):
    """Views (rejected ones with their reason), the indices of the usable ones, their board
    planes, and every usable view's candidate segments."""
    views: list[View] = []
    usable: list[int] = []
    cands: list[Candidate] = []
    for rv in raw:
        base = View(rv.t_ns, rv.index, rv.n_scans, target=rv.target)
        if rv.image_reason is not None or rv.target is None:
            views.append(replace(base, reason=rv.image_reason or "image: no target"))
            continue
        if rv.scan is None:
            views.append(replace(base, reason="laser: no scan near the image time"))
            continue
        placement = placement_for(stand, rv.target.T_C_O, None, None)
        found = sorted(
            board_candidates(rv.scan, list(rv.segments), stand, placement, config.laser_settings),
            key=lambda c: c[0],
        )[: config.consensus.max_candidates]
        if not found:
            views.append(replace(base, reason="laser: no board plate segment on the laser line"))
            continue
        cands.extend(_candidate(len(usable), obs) for _, obs in found)
        usable.append(len(views))
        views.append(base)
    return views, usable, cands


def _candidate(k: int, obs: LaserObservation) -> Candidate:
    p = obs.segments["board"].points_L[:, :2]
    return Candidate(k, obs, np.array([p[0], p[len(p) // 2], p[-1]]))


def choose_board_segments(
    raw: list[RawView],
    stand: CheckerboardStand,
    nominal: np.ndarray | None,
    config: CalibrateConfig,
) -> ConsensusResult:
    """Every view's board segment chosen across views, and ``T_CL`` on the chosen ones.

    Raises:
        CalibrationError: fewer than two views with a target and a board-like segment, or
            no hypothesis that at least ``min_views`` views agree on.
    """
    views, usable, cands = _candidates_of(raw, stand, config)
    if len(usable) < 2:
        raise CalibrationError(
            f"checkerboard: {len(usable)} view(s) with a chessboard in the image and a "
            "board-sized segment in the scan, at least 2 needed"
        )
    bases = [views[i] for i in usable]
    accepted, chosen, miss, solution, prior = consensus(bases, cands, nominal, config)
    planes = [board_plane_C(v.target.T_C_O) for v in bases]  # type: ignore[union-attr]
    T = solution.T_C_L
    trim = not solution.analysis.unobservable
    for i, vi in enumerate(usable):
        if accepted[i] and trim:
            views[vi] = _trimmed(views[vi], cands[chosen[i]].obs, stand, T, config)
        elif accepted[i]:
            views[vi] = replace(views[vi], laser=cands[chosen[i]].obs)
        else:
            views[vi] = replace(
                views[vi],
                reason=_mismatch_reason(T, planes[i], cands, i, miss[i], int(accepted.sum())),
            )
    return ConsensusResult(views, solution, prior)


def _trimmed(
    view: View, obs: LaserObservation, stand: CheckerboardStand, T: np.ndarray, config
) -> View:
    """The view with its segment cut to the board's outline through ``T`` (a hand or an
    arm continuing the board's line is not the board), when ``T`` is wholly from data."""
    assert view.target is not None
    cut = trim_to_board(obs, stand, placement_for(stand, view.target.T_C_O, T, None))
    if len(cut.segments["board"].angles) < config.laser_settings.min_points:
        return replace(view, reason="laser: the board segment lies outside the board's outline")
    return replace(view, laser=cut)


def start_from_views(views: list[View], config: CalibrateConfig) -> np.ndarray:
    """A well-posed first ``T_CL`` for views whose segments are already chosen."""
    cands = [_candidate(k, v.laser) for k, v in enumerate(views)]  # type: ignore[arg-type]
    return consensus(views, cands, None, config)[3].T_C_L


def consensus(
    bases: list[View], cands: list[Candidate], nominal: np.ndarray | None, config
) -> tuple[np.ndarray, np.ndarray, np.ndarray, ObservableSolution, Prior]:
    """RANSAC over views: (accepted views, chosen candidate, miss per view, fit, prior)."""
    cs = config.consensus
    planes = [board_plane_C(v.target.T_C_O) for v in bases]
    normals = np.array([n for n, _ in planes])
    v_up, _ = session_vertical(normals, config)
    height = config.priors.laser_height_m or 0.0
    hyps = _hypotheses(cands, planes, v_up, height, nominal, cs.max_hypotheses, config.seed)
    n_views = len(bases)
    tol = cs.hypothesis_tol_m
    best_T, best_key = None, (-1, 0.0)
    for T in hyps:
        _, miss = _best_per_view(T, planes, cands, n_views)
        key = (int((miss < tol).sum()), -float(np.sum(np.minimum(miss, tol))))
        if key > best_key:
            best_T, best_key = T, key
    need = max(config.min_views, 3)
    if best_T is None or best_key[0] < need:
        raise CalibrationError(
            f"checkerboard: no T_CL puts a scan segment on the board plane in {need} views "
            f"(best: {max(best_key[0], 0)} of {n_views} views with a board-sized segment); "
            "the scans may not cross the boards"
        )
    T = best_T
    accepted = np.zeros(n_views, bool)
    solution: ObservableSolution | None = None
    prior: Prior | None = None
    for _ in range(LO_ROUNDS):
        scale = None if solution is None else solution.range_scale
        chosen, miss = _best_per_view(T, planes, cands, n_views, scale)
        limit = tol if solution is None else _accept_limit(solution, config)
        new = miss < limit
        if solution is not None and (np.array_equal(new, accepted) or new.sum() < need):
            break  # settled, or narrowing would leave too few: keep the last accepted set
        accepted = new
        used = [replace(bases[i], laser=cands[chosen[i]].obs) for i in np.flatnonzero(accepted)]
        solution, prior = fit_views(used, T, nominal, config)
        T = solution.T_C_L
    assert solution is not None and prior is not None
    chosen, miss = _best_per_view(T, planes, cands, n_views, solution.range_scale)
    return accepted, chosen, miss, solution, prior


def _accept_limit(solution: ObservableSolution, config) -> float:
    """Largest miss of an accepted view: the fixed floor, or the others' robust spread."""
    res, idx = solution.residuals_m, solution.view
    rms = np.sqrt(np.bincount(idx, weights=res**2) / np.maximum(np.bincount(idx), 1))
    med = float(np.median(rms))
    mad = 1.4826 * float(np.median(np.abs(rms - med)))
    return max(config.consensus.accept_tol_m, med + config.outlier_sigma * mad)


def _mismatch_reason(T, plane, cands, i: int, miss: float, others: int) -> str:
    """Why a view's scan has no segment on its image's board plane, with the numbers."""
    n, _ = plane
    m = T[:3, :3].T @ n
    rho = max(float(np.linalg.norm(m[:2])), 1e-9)
    own = [c for c in cands if c.view == i]
    nearest = min(own, key=lambda c: _miss(T, plane, c.probe_L))
    cos = abs(float(nearest.obs.segments["board"].normal @ m[:2])) / rho
    turned = math.degrees(math.acos(min(1.0, cos)))
    return (
        f"laser: no segment on the image's board plane (nearest {1000 * miss:.0f} mm RMS off, "
        f"turned {turned:.0f}° from it) while {others} other views agree: "
        "image and scan of different board poses (mismatched pair?)"
    )


def _hypotheses(cands, planes, v_up, height, guess, limit, seed) -> list[np.ndarray]:
    """The nominal mounting, or level lasers from pairs of candidates in different views."""
    if guess is not None:
        return [guess]
    pairs = [
        (a, b)
        for a in range(len(cands))
        for b in range(a + 1, len(cands))
        if cands[a].view != cands[b].view
    ]
    if len(pairs) > limit // 2:
        rng = np.random.default_rng(seed)
        pairs = [pairs[k] for k in rng.choice(len(pairs), limit // 2, replace=False)]
    out = []
    for flip in (False, True):
        B = _level_frame(v_up, flip)
        for a, b in pairs:
            T = _pair_hypothesis(B, v_up, planes, [cands[a], cands[b]], height)
            if T is not None:
                out.append(T)
    return out

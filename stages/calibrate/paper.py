"""The paper's method (Morozov et al. 2024, eq. 1–9) on the modified stand.

Per view, the laser feature points p2, p3, p4 give the distances p23 and p34
(eq. 1), the position of p3 on the diagonal, p_B3 (eq. 2), and the stand
coordinates of p3 (eq. 3), p2 and p4 (eq. 4–7, with the two roots of α of
eq. 5).  The stand coordinates are mapped into the image with the ring
homography H (eq. 8) and become bearings (eq. 9).  ``T_CL`` is then the pose
of the laser plane that best projects every laser point of every view onto
its image point: planar PnP (IPPE) refined by reprojection least squares.

Interpretations (docs/calibration.md): eq. 4's second line is the distance
from D (p_D4, with p_D3 = √2·b − p_B3) and eq. 7's left side is p4, as the
paper's slips are fixed; p34 is measured along the laser line by default
(the plates' step d is not part of the square's flat geometry that eq. 2–7
describe; ``p34_mode: euclidean`` takes ‖p3 − p4‖ literally); p24 of eq. 5 is
p23 + p34, the length eq. 2 divides by; p4 lies on the back plate (x = d,
SPEC 3.1) and is projected with the plate pose from H and K, since H maps
only the front plane.  The laser points on the front plate between p2 and p3
are used too (the paper: "all laser points of the stand's line segments"),
at their fraction of the way from p2 to p3.  The root of α is the one whose
correspondences agree with a single ``T_CL`` over all views.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hybridnav.datasets.stands import Morozov2024Stand, RingStand
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.observations import LaserObservation, TargetObservation, View
from hybridnav.stages.calibrate.posemath import initial_pnp, kabsch, project, refine_pnp
from hybridnav.stages.calibrate.results import (
    MethodResult,
    ViewOutcome,
    initial_outcomes,
    require_views,
    robust_outliers,
)

SQRT2 = math.sqrt(2.0)
RANSAC_TRIALS = 200
MAX_ROUNDS = 6
ROOTS_COINCIDE_PX = 1.0
"""Image distance below which the two roots of α give the same points (no choice to make)."""


@dataclass(frozen=True)
class StandCoordinates:
    """Eq. 1–7 of one view: the feature distances and p2, p3, p4 in O for each root of α."""

    p23: float
    p34: float
    """‖p3 − p4‖ in the laser plane (eq. 1 literally)."""
    p34_line: float
    """p3 to p4 along the laser line (what eq. 2 uses by default)."""
    pB3: float
    alpha: tuple[float, ...]
    p_O: np.ndarray
    """(roots, 3, 3): p2, p3, p4 in O for each root of α."""


def stand_coordinates(
    laser: LaserObservation, stand: Morozov2024Stand, euclidean_p34: bool
) -> StandCoordinates:
    """Paper eq. 1–7 for one view of the modified stand."""
    b = stand.b
    p2, p3, p4 = (laser.feature(k) for k in ("p2", "p3", "p4"))
    along = np.array([-laser.segments["front"].normal[1], laser.segments["front"].normal[0]])
    p23 = float(np.linalg.norm(p2 - p3))  # eq. 1
    p34 = float(np.linalg.norm(p3 - p4))
    p34_line = abs(float(along @ (p4 - p3)))
    q34 = p34 if euclidean_p34 else p34_line
    pB3 = p23 * SQRT2 * b / (p23 + q34)  # eq. 2
    p3_O = np.array([0.0, pB3 / SQRT2 - b / 2.0, -pB3 / SQRT2 + b / 2.0])  # eq. 3
    p24 = p23 + q34
    a1 = math.asin(min(1.0, b / p24))  # eq. 5
    roots = (a1,) if abs(a1 - math.pi / 2.0) < 1e-12 else (a1, math.pi - a1)
    pD3 = SQRT2 * b - pB3
    pts = []
    for alpha in roots:
        c = math.cos(math.pi - math.pi / 4.0 - alpha)
        pB2 = math.sqrt(max(pB3**2 + p23**2 - 2.0 * pB3 * p23 * c, 0.0))  # eq. 4, first line
        pD4 = math.sqrt(max(pD3**2 + q34**2 - 2.0 * pD3 * q34 * c, 0.0))  # eq. 4, second (fixed)
        p2_O = np.array([0.0, -b / 2.0, b / 2.0 - pB2])  # eq. 6
        p4_O = np.array([stand.d, b / 2.0, pD4 - b / 2.0])  # eq. 7 (left side p4), x = d
        pts.append([p2_O, p3_O, p4_O])
    return StandCoordinates(p23, p34, p34_line, pB3, roots, np.array(pts))


def front_fractions(
    laser: LaserObservation, front: str, a: str, b: str
) -> tuple[np.ndarray, np.ndarray]:
    """Front-plate laser points (M, 3) and their fraction of the way from edge ``a`` to ``b``."""
    seg = laser.segments[front]
    along = np.array([-seg.normal[1], seg.normal[0]])
    pa, pb = laser.feature(a), laser.feature(b)
    pts = seg.points_L
    t = (pts[:, :2] - pa) @ along / float((pb - pa) @ along)
    keep = (t > 0.0) & (t < 1.0)
    return pts[keep], t[keep]


def image_points(target: TargetObservation, p_O: np.ndarray, K: np.ndarray) -> np.ndarray:
    """Undistorted pixels of stand points: eq. 8 (H) on the front plane, the pose elsewhere."""
    out = np.empty((len(p_O), 2))
    front = np.abs(p_O[:, 0]) < 1e-12
    if np.any(front):
        h = np.column_stack([p_O[front, 1], p_O[front, 2], np.ones(int(front.sum()))]) @ target.H.T
        out[front] = h[:, :2] / h[:, 2:]
    if np.any(~front):
        out[~front] = project(target.T_C_O, p_O[~front], K)
    return out


@dataclass(frozen=True)
class Hypothesis:
    """One root's correspondences of one view: laser points (N, 3) ↔ undistorted pixels (N, 2)."""

    obj_L: np.ndarray
    px: np.ndarray
    key_L: np.ndarray
    """p2, p3, p4 in L (3, 3), for the consensus."""
    key_C: np.ndarray
    """p2, p3, p4 in C through the plate pose (3, 3)."""


def hypotheses(
    view: View, coords: np.ndarray, K: np.ndarray, names: tuple[str, ...]
) -> list[Hypothesis]:
    """Correspondences of every root: ``coords`` (roots, k, 3) are the stand points of ``names``."""
    laser, target = view.laser, view.target
    assert laser is not None and target is not None
    pts, t = front_fractions(laser, "front", names[0], names[1])
    key_L = np.array([[*laser.feature(n), 0.0] for n in names])
    out = []
    for c in coords:
        interior = c[0] + t[:, None] * (c[1] - c[0])
        p_O = np.vstack([c, interior])
        obj = np.vstack([key_L, pts])
        key_C = c @ target.T_C_O[:3, :3].T + target.T_C_O[:3, 3]
        out.append(Hypothesis(obj, image_points(target, p_O, K), key_L, key_C))
    return out


def consensus_roots(
    hyps: dict[int, list[Hypothesis]], guess: np.ndarray | None, seed: int
) -> dict[int, int]:
    """A root per view that one ``T_CL`` explains: from the guess, or RANSAC over views."""
    keys = list(hyps)
    if all(len(h) == 1 for h in hyps.values()):
        return dict.fromkeys(keys, 0)
    if guess is None:
        guess = _ransac(hyps, seed)
    choice = {}
    for k in keys:
        d = [np.linalg.norm(h.key_L @ guess[:3, :3].T + guess[:3, 3] - h.key_C) for h in hyps[k]]
        choice[k] = int(np.argmin(d))
    return choice


def _ransac(hyps: dict[int, list[Hypothesis]], seed: int) -> np.ndarray:
    """``T_CL`` from three views at a time (every root combination), scored on all views."""
    keys = list(hyps)
    rng = np.random.default_rng(seed)
    best, best_score = np.eye(4), np.inf
    n = len(keys)
    trials = min(RANSAC_TRIALS, max(1, math.comb(n, min(3, n))))
    for _ in range(trials):
        pick = rng.choice(n, size=min(3, n), replace=False)
        sets = [hyps[keys[i]] for i in pick]
        for combo in np.ndindex(*[len(s) for s in sets]):
            P_L = np.vstack([s[c].key_L for s, c in zip(sets, combo, strict=True)])
            P_C = np.vstack([s[c].key_C for s, c in zip(sets, combo, strict=True)])
            T = kabsch(P_L, P_C)
            score = 0.0
            for k in keys:
                d = min(
                    float(
                        np.sqrt(
                            np.mean(
                                np.sum((h.key_L @ T[:3, :3].T + T[:3, 3] - h.key_C) ** 2, axis=1)
                            )
                        )
                    )
                    for h in hyps[k]
                )
                score += min(d, 0.05)
            if score < best_score:
                best, best_score = T, score
    return best


def solve_correspondences(
    hyps: dict[int, list[Hypothesis]],
    choice: dict[int, int],
    K: np.ndarray,
    T0: np.ndarray | None,
) -> tuple[np.ndarray, np.ndarray, dict[int, float]]:
    """PnP over every view's chosen correspondences; per-view RMS pixel residuals."""
    keys = list(choice)
    obj = np.vstack([hyps[k][choice[k]].obj_L for k in keys])
    px = np.vstack([hyps[k][choice[k]].px for k in keys])
    start = initial_pnp(obj, px, K) if T0 is None else T0
    if start is None:
        start = np.eye(4)
    T, cov, res = refine_pnp(obj, px, K, start)
    sizes = [len(hyps[k][choice[k]].obj_L) for k in keys]
    per_view, i = {}, 0
    for k, n in zip(keys, sizes, strict=True):
        per_view[k] = float(np.sqrt(np.mean(res[i : i + n] ** 2)))
        i += n
    return T, cov, per_view


def view_rms(h: Hypothesis, T: np.ndarray, K: np.ndarray) -> float:
    return float(np.sqrt(np.mean(np.sum((project(T, h.obj_L, K) - h.px) ** 2, axis=1))))


def root_label(hs: list[Hypothesis], rms: list[float], chosen: int, ambiguity: float) -> str:
    """``1``/``2`` (the chosen root), ``1=2`` (the roots give the same image points), or
    ``ambiguous`` (they differ, yet the other root fits within ``ambiguity`` times)."""
    if len(hs) == 1:
        return "1"
    sep = float(np.max(np.linalg.norm(hs[0].px[:3] - hs[1].px[:3], axis=1)))
    if sep < ROOTS_COINCIDE_PX:
        return "1=2"
    if rms[1 - chosen] < ambiguity * rms[chosen]:
        return "ambiguous"
    return str(chosen + 1)


def correspondence_method(
    method: str,
    views: list[View],
    hyps: dict[int, list[Hypothesis]],
    features: dict[int, dict[str, float | str]],
    K: np.ndarray,
    guess: np.ndarray | None,
    config: CalibrateConfig,
) -> MethodResult:
    """Roots, PnP, ambiguity and outlier tests shared by the paper and Hoang methods."""
    outcomes = initial_outcomes(views)
    require_views(method, views, outcomes, config.min_views)
    choice = consensus_roots(hyps, guess, config.seed)
    T: np.ndarray | None = None
    for _ in range(MAX_ROUNDS):
        require_views(method, views, outcomes, config.min_views)
        active = {k: c for k, c in choice.items() if outcomes[k].accepted}
        T, _, _ = solve_correspondences(hyps, active, K, T)
        rms = {k: [view_rms(h, T, K) for h in hs] for k, hs in hyps.items()}
        new_choice = {k: int(np.argmin(r)) for k, r in rms.items()}
        changed = new_choice != choice
        choice = new_choice
        rejected = False
        keys = list(active)
        bad = robust_outliers(
            np.array([rms[k][choice[k]] for k in keys]), config.outlier_sigma, floor=2.0
        )
        for k, is_bad in zip(keys, bad, strict=True):
            r = rms[k]
            if is_bad:
                outcomes[k] = ViewOutcome(
                    False, f"outlier: {method} reprojection {r[choice[k]]:.1f} px", r[choice[k]]
                )
                rejected = True
            elif root_label(hyps[k], r, choice[k], config.alpha_ambiguity) == "ambiguous":
                outcomes[k] = ViewOutcome(
                    False,
                    f"{method}: the two roots of alpha fit alike ({r[choice[k]]:.1f} vs "
                    f"{r[1 - choice[k]]:.1f} px)",
                    r[choice[k]],
                )
                rejected = True
        if not changed and not rejected:
            break
    require_views(method, views, outcomes, config.min_views)
    active = {k: c for k, c in choice.items() if outcomes[k].accepted}
    T, cov, _ = solve_correspondences(hyps, active, K, T)
    for k, hs in hyps.items():
        r = [view_rms(h, T, K) for h in hs]
        features[k]["alpha_root"] = root_label(hs, r, choice[k], config.alpha_ambiguity)
        if outcomes[k].accepted:
            outcomes[k] = ViewOutcome(True, "", r[choice[k]])
    all_res = [view_rms(hyps[k][c], T, K) for k, c in active.items()]
    return MethodResult(
        method=method,
        T_C_L=T,
        covariance=cov,
        outcomes=outcomes,
        laser_rms_m=None,
        reprojection_rms_px=float(np.sqrt(np.mean(np.square(all_res)))),
        features=features,
    )


def calibrate_paper(
    views: list[View],
    stand: RingStand,
    K: np.ndarray,
    guess: np.ndarray | None,
    config: CalibrateConfig,
) -> MethodResult:
    """``T_CL`` by the paper's method on a ``morozov2024`` stand."""
    assert isinstance(stand, Morozov2024Stand)
    hyps, features = {}, {}
    for v in views:
        if not v.valid:
            continue
        assert v.laser is not None
        sc = stand_coordinates(v.laser, stand, config.paper_p34 == "euclidean")
        hyps[v.t_ns] = hypotheses(v, sc.p_O, K, ("p2", "p3", "p4"))
        features[v.t_ns] = {"p23": sc.p23, "p34": sc.p34, "p34_line": sc.p34_line, "pB3": sc.pB3}
    return correspondence_method("paper", views, hyps, features, K, guess, config)

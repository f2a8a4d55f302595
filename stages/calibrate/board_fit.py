"""The chessboard's plane constraint solved on chosen views: the beams, the prior, the fit.

The laser's board beams must lie on each view's board plane (Zhang and Pless
2004).  ``fit_views`` stacks them, judges which prior applies — the nominal
mounting; on a session whose boards all share one vertical, the level laser
and the given (or unknown) height; otherwise none — and hands both to the
observable-subspace solve (``observability.py``), so that the estimate is
well-posed on any set of views and says which of its directions the views
determined (docs/decisions/27-observability-priors.md).
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.observability import (
    BoardBeams,
    ObservableSolution,
    Prior,
    normal_spread_deg,
    solve_observable,
)
from hybridnav.stages.calibrate.observations import View
from scipy.stats import f as f_dist


def board_plane_C(T_C_O: np.ndarray) -> tuple[np.ndarray, float]:
    """The board's plane ``n·X = d`` in the camera (n the board normal x_O)."""
    n = T_C_O[:3, 0]
    return n, float(n @ T_C_O[:3, 3])


def session_vertical(normals: np.ndarray, config: CalibrateConfig) -> tuple[np.ndarray, bool]:
    """Up in the camera, and whether every board shares it (degenerate board motion).

    When the normals' RMS angle out of a common plane is below
    ``consensus.degenerate_spread_deg``, that plane's axis is the vertical every
    board stands along; otherwise the camera's −y stands in for it.
    """
    spread, axis = normal_spread_deg(normals)
    degenerate = spread < config.consensus.degenerate_spread_deg
    v_up = axis if degenerate else np.array([0.0, -1.0, 0.0])
    return (-v_up if v_up[1] > 0 else v_up), degenerate


def board_beams(views: list[View]) -> BoardBeams:
    """Every board beam of the views, with its view's plane."""
    parts: dict[str, list[np.ndarray]] = {k: [] for k in ("n", "d", "dirs", "r", "sigma", "view")}
    for i, v in enumerate(views):
        assert v.laser is not None and v.target is not None
        seg = v.laser.segments["board"]
        n, d = board_plane_C(v.target.T_C_O)
        m = len(seg.angles)
        parts["n"].append(np.tile(n, (m, 1)))
        parts["d"].append(np.full(m, d))
        parts["dirs"].append(np.column_stack([np.cos(seg.angles), np.sin(seg.angles), np.zeros(m)]))
        parts["r"].append(seg.ranges)
        parts["sigma"].append(seg.sigma)
        parts["view"].append(np.full(m, i))
    return BoardBeams(**{k: np.concatenate(v) for k, v in parts.items()})


def make_prior(
    T: np.ndarray, guess: np.ndarray | None, v_up: np.ndarray, degenerate: bool, config
) -> Prior:
    """The prior: the nominal mounting; or, on a degenerate session, the level laser and the
    given (or unknown) height; otherwise none (every direction must come from the data)."""
    p = config.priors
    free_r, free_t = math.radians(p.free_rotation_sigma_deg), p.free_translation_sigma_m
    scale = (f"range scale 1 ± {p.range_scale_sigma:.2f}",)
    if guess is not None:
        sr, st = math.radians(p.nominal_rotation_sigma_deg), p.nominal_translation_sigma_m
        what = (
            *(f"nominal T_BS ± {p.nominal_rotation_sigma_deg:g}°",) * 3,
            *(f"nominal T_BS ± {1000 * st:g} mm",) * 3,
        )
        sigma = np.array([sr, sr, sr, st, st, st, p.range_scale_sigma])
        forced = np.zeros(7, bool)
        forced[[0, 1, 5]] = degenerate
        return Prior(guess, sigma, np.ones(7, bool), (*what, *scale), v_up, forced)
    sigma = np.array([free_r, free_r, free_r, free_t, free_t, free_t, p.range_scale_sigma])
    held = np.zeros(7, bool)
    held[6] = True
    what = ["none"] * 6 + list(scale)
    if degenerate and p.level_laser:
        lv = math.radians(p.level_sigma_deg)
        sigma[0] = sigma[1] = lv
        held[0] = held[1] = True
        what[0] = what[1] = f"level-laser assumption ± {p.level_sigma_deg:g}°"
        height = p.laser_height_m
        sigma[5] = p.unknown_height_sigma_m if height is None else p.laser_height_sigma_m
        held[5] = True
        what[5] = (
            f"not measured: held at 0 ± {1000 * p.unknown_height_sigma_m:g} mm "
            "(set calibrate.priors.laser_height_m)"
            if height is None
            else f"calibrate.priors.laser_height_m = {height:g} ± "
            f"{1000 * p.laser_height_sigma_m:g} mm"
        )
        forced = np.zeros(7, bool)
        forced[[0, 1, 5]] = True
        return Prior(T, sigma, held, tuple(what), v_up, forced)
    return Prior(T, sigma, held, tuple(what), v_up)


def fit_views(
    views: list[View], T: np.ndarray, nominal: np.ndarray | None, config: CalibrateConfig
) -> tuple[ObservableSolution, Prior]:
    """``T_CL`` from the board beams of ``views`` (each with its chosen segment), from ``T``.

    A global range scale is estimated only when it explains the views significantly
    better than scale 1 (F-test on the per-view mean squares: the views, not the
    beams, are the independent units, since a bent board or a reflectance bias is
    shared by every beam of a view); with boards at nearly one distance a scale and
    a shift along the line of sight cannot be told apart, and it stays 1.
    """
    normals = np.array([board_plane_C(v.target.T_C_O)[0] for v in views])  # type: ignore[union-attr]
    v_up, degenerate = session_vertical(normals, config)
    prior = make_prior(T, nominal, v_up, degenerate, config)
    beams = board_beams(views)
    fixed = solve_observable(beams, prior, normals, config, fit_scale=False)
    if not config.priors.fit_range_scale:
        return _with_test(fixed, "calibrate.priors.fit_range_scale off"), prior
    free = solve_observable(beams, prior, normals, config, fit_scale=True)
    group = pose_groups(views)
    n_poses = int(group.max()) + 1
    ss0 = _pose_sum(fixed.view_mean_squares(), group)
    ss1 = _pose_sum(free.view_mean_squares(), group)
    dof = n_poses - free.analysis.rank
    if dof < 1:
        why = f"not testable: {n_poses} distinct board poses, {free.analysis.rank} unknowns"
        return _with_test(fixed, "held at 1: " + why), prior
    F = (ss0 - ss1) / max(ss1 / dof, 1e-30)
    crit = float(f_dist.ppf(config.priors.range_scale_confidence, 1, dof))
    text = (
        f"F = {F:.1f} against {crit:.1f} over {n_poses} distinct board poses (RMS "
        f"{1000 * math.sqrt(ss0 / n_poses):.1f} mm at scale 1, "
        f"{1000 * math.sqrt(ss1 / n_poses):.1f} mm at {free.range_scale:.4f})"
    )
    if crit < F:
        return _with_test(free, "estimated: " + text), prior
    return _with_test(fixed, "held at 1: " + text), prior


POSE_TOL_M = 0.01
"""Views whose boards lie within this (m, at three points of the board) are one pose seen
again."""


def pose_groups(views: list[View]) -> np.ndarray:
    """Label per view: views of the same board pose (a board held still over several
    frames) share one, so that a test counts poses, not repeated frames."""
    corners = np.array([[-0.2, -0.2], [0.2, -0.2], [0.0, 0.2]])
    keys = []
    for v in views:
        T = v.target.T_C_O  # type: ignore[union-attr]
        keys.append(np.concatenate([T[:3, 1:3] @ c + T[:3, 3] for c in corners]))
    labels = np.full(len(views), -1)
    n = 0
    for i in range(len(views)):
        if labels[i] >= 0:
            continue
        for j in range(i, len(views)):
            if labels[j] < 0 and np.max(np.abs(keys[j] - keys[i])) < POSE_TOL_M:
                labels[j] = n
        n += 1
    return labels


def _pose_sum(per_view: np.ndarray, group: np.ndarray) -> float:
    """Sum over poses of each pose's mean of its views' mean squares."""
    n = np.bincount(group)
    return float(np.sum(np.bincount(group, weights=per_view) / n))


def _with_test(sol: ObservableSolution, text: str) -> ObservableSolution:
    return replace(sol, analysis=replace(sol.analysis, range_scale_test=text))

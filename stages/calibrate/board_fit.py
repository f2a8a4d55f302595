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
        return Prior(guess, sigma, np.ones(7, bool), (*what, *scale), v_up)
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
    return Prior(T, sigma, held, tuple(what), v_up)


def fit_views(
    views: list[View], T: np.ndarray, nominal: np.ndarray | None, config: CalibrateConfig
) -> tuple[ObservableSolution, Prior]:
    """``T_CL`` from the board beams of ``views`` (each with its chosen segment), from ``T``."""
    normals = np.array([board_plane_C(v.target.T_C_O)[0] for v in views])  # type: ignore[union-attr]
    v_up, degenerate = session_vertical(normals, config)
    prior = make_prior(T, nominal, v_up, degenerate, config)
    return solve_observable(board_beams(views), prior, normals, config), prior

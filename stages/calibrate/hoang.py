"""The original method and stand (Hoang, Hernández and Jo 2014), the paper's baseline.

On the ``hoang2014`` stand the plate is the triangle A-B-D alone: the scan
line shows p2 (left edge) and p3 (the diagonal, where the plate ends) and
then the far background, so the right edge of the square, p4, is never
measured.  Without p34, eq. 2 and eq. 5 cannot be evaluated; the reading
taken here (SPEC 3.2, "from the geometry of the square alone") is that the
line is taken perpendicular to the left edge, α = π/2: then p24 = b, so
p34 = b − p23, p_B3 = √2·p23 (eq. 2), p_B2 = p23 (eq. 4), and p2, p3 follow
from eq. 3 and 6.  A tilted line therefore biases p2 and p3 along the
edges, which is the weakness the modified stand removes by measuring p4.
The same correspondence pipeline as the paper's method follows (front-plate
laser points and p2, p3 through H, PnP on the laser plane, refinement).

Which end of the segment is p2 the laser cannot say (the plate ends in a
jump on both sides): the side is one unknown of the whole session (how the
laser is mounted), taken from the nominal ``T_BS`` when there is one, else
the side whose PnP fits better.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from hybridnav.datasets.errors import CalibrationError
from hybridnav.datasets.stands import RingStand
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.observations import LaserObservation, View
from hybridnav.stages.calibrate.paper import Hypothesis, correspondence_method, hypotheses
from hybridnav.stages.calibrate.results import MethodResult

SQRT2 = math.sqrt(2.0)


def hoang_coordinates(p23: float, stand: RingStand) -> np.ndarray:
    """p2 and p3 in O (1 root, 2 points, 3) under α = π/2."""
    b = stand.b
    pB3 = SQRT2 * p23
    p3_O = np.array([0.0, pB3 / SQRT2 - b / 2.0, -pB3 / SQRT2 + b / 2.0])
    p2_O = np.array([0.0, -b / 2.0, b / 2.0 - p23])
    return np.array([[p2_O, p3_O]])


def swapped(laser: LaserObservation) -> LaserObservation:
    """The observation with its two ends exchanged (p2 ↔ p3)."""
    return replace(laser, edges={"p2": laser.edges["p3"], "p3": laser.edges["p2"]})


def _side_hypotheses(views: list[View], stand: RingStand, K: np.ndarray, swap: bool):
    hyps: dict[int, list[Hypothesis]] = {}
    features: dict[int, dict[str, float | str]] = {}
    for v in views:
        if not v.valid:
            continue
        assert v.laser is not None
        laser = swapped(v.laser) if swap else v.laser
        p23 = float(np.linalg.norm(laser.feature("p2") - laser.feature("p3")))
        hyps[v.t_ns] = hypotheses(
            replace(v, laser=laser), hoang_coordinates(p23, stand), K, ("p2", "p3")
        )
        features[v.t_ns] = {
            "p23": p23,
            "p34": stand.b - p23,
            "p34_line": stand.b - p23,
            "pB3": SQRT2 * p23,
        }
    return hyps, features


def _side_from_guess(views: list[View], guess: np.ndarray) -> bool:
    """True when the guess says the higher-bearing end is p3 (the laser mounted upside down)."""
    votes = 0
    for v in views:
        if not v.valid:
            continue
        assert v.laser is not None and v.target is not None
        T_O_L = np.linalg.inv(v.target.T_C_O) @ guess
        y = [float((T_O_L @ np.array([*v.laser.feature(k), 0.0, 1.0]))[1]) for k in ("p2", "p3")]
        votes += 1 if y[0] > y[1] else -1
    return votes > 0


def calibrate_hoang(
    views: list[View],
    stand: RingStand,
    K: np.ndarray,
    guess: np.ndarray | None,
    config: CalibrateConfig,
) -> MethodResult:
    """``T_CL`` by the original method on a ``hoang2014`` stand."""
    sides = [_side_from_guess(views, guess)] if guess is not None else [False, True]
    best: MethodResult | None = None
    error: CalibrationError | None = None
    for swap in sides:
        hyps, features = _side_hypotheses(views, stand, K, swap)
        try:
            res = correspondence_method("hoang", views, hyps, features, K, guess, config)
        except CalibrationError as exc:
            error = exc
            continue
        if best is None or (res.used, -(res.reprojection_rms_px or 0.0)) > (
            best.used,
            -(best.reprojection_rms_px or 0.0),
        ):
            best = res
    if best is None:
        assert error is not None
        raise error
    return best

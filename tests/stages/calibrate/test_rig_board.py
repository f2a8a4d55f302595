"""Mobile-robot chessboard sessions (``datasets.simulate.rig_board``) through the checkerboard.

Every board upright and turned only about the vertical, a 360° laser, a box
and a wall beside the board, two mismatched image/scan pairs, no mounting
guess: the segments are chosen across views, the mismatched pairs rejected
with their reason, the observable directions solved and the unobservable ones
(the laser's height and tilt) held at their prior with its σ.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hybridnav.benchmarks.bench_calibrate_rig import raw_views, run_session
from hybridnav.datasets.simulate.rig_board import RigBoardOptions, simulate_rig_board
from hybridnav.stages.calibrate.calibrate import calibrate_views
from hybridnav.stages.calibrate.config import CalibrateConfig

CONFIG = CalibrateConfig(method="all", overlays=False)
HELD = {
    "laser roll (rotation about its x axis)",
    "laser pitch (rotation about its y axis)",
    "laser height above the camera (laser z axis)",
}


def _height_config(height: float) -> CalibrateConfig:
    return CONFIG.model_copy(
        update={"priors": CONFIG.priors.model_copy(update={"laser_height_m": height})}
    )


@pytest.fixture(scope="module")
def yaw_only_run():
    session = simulate_rig_board(RigBoardOptions(motion="yaw_only", mismatched=2, seed=7))
    config = _height_config(-0.047)  # measured 3 mm off the true −50 mm
    run = calibrate_views(raw_views(session, config), session.stand, session.K, None, config)
    return session, run


def test_mismatched_pairs_rejected_with_their_reason(yaw_only_run) -> None:
    session, run = yaw_only_run
    res = run.results["checkerboard"]
    for sim, view in zip(session.views, run.views, strict=True):
        outcome = res.outcomes[view.t_ns]
        assert outcome.accepted != sim.mismatched, (view.index, outcome.reason)
        if sim.mismatched:
            assert "mismatched pair" in outcome.reason


def test_unobservable_directions_equal_their_prior(yaw_only_run) -> None:
    _, run = yaw_only_run
    res = run.results["checkerboard"]
    axes = {a["name"]: a for a in res.observability["axes"]}
    assert {n for n, a in axes.items() if a["source"] == "prior"} == HELD
    height = axes["laser height above the camera (laser z axis)"]
    assert height["sigma"] == pytest.approx(5.0, rel=1e-3)  # the prior's 5 mm
    up = res.T_C_L[:3, 2]  # held level: the laser's z axis is the boards' vertical
    assert res.T_C_L[:3, 3] @ up == pytest.approx(-0.047, abs=1e-6)  # the measured height
    assert up @ np.array([0.0, -1.0, 0.0]) > math.cos(math.radians(1.0))
    assert any("not determined by the views" in w for w in res.warnings)
    assert "not run" in run.failures["joint"]  # joint has no prior for them


def test_observable_directions_as_good_as_full_motion() -> None:
    full = run_session(RigBoardOptions(motion="full", mismatched=2, seed=7), CONFIG)
    yaw = run_session(RigBoardOptions(motion="yaw_only", mismatched=2, seed=7), CONFIG)
    for r in (full, yaw):
        assert r["distractor_picks"] == 0 and r["good_rejected"] == 0
        assert r["mismatched_found"] == 2
    # the level prior is off by the true 0.5° tilt: that bounds the yaw-only errors
    assert yaw["yaw_error_deg"] < 0.3 and yaw["horizontal_error_mm"] < 5.0
    assert full["yaw_error_deg"] < 0.3 and full["horizontal_error_mm"] < 5.0


def test_range_scale_estimated_not_absorbed_into_a_tilt() -> None:
    r = run_session(
        RigBoardOptions(motion="yaw_only", range_scale=0.95, mismatched=2, seed=7), CONFIG
    )
    assert r["range_scale_error"] < 0.01, r["range_scale"]
    assert r["tilt_error_deg"] < 1.0  # held level (the truth is tilted 0.7°), no 16° pitch
    assert r["laser_rms_mm"] < 5.0


def test_full_motion_observes_everything() -> None:
    session = simulate_rig_board(RigBoardOptions(motion="full", seed=8))
    run = calibrate_views(raw_views(session, CONFIG), session.stand, session.K, None, CONFIG)
    res = run.results["checkerboard"]
    assert res.observability["unobservable"] == []
    assert "joint" in run.results
    err = np.linalg.norm(res.T_C_L[:3, 3] - session.T_C_L[:3, 3])
    assert err < 0.01 and math.isfinite(res.laser_rms_m)

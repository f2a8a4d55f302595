"""Degenerate scan matches: in a tunnel the factor constrains only what the laser sees.

Scans are cast in the simulator's straight tunnel from two standing poses 0.5 m
apart along its axis (no sweep skew), and matched by the fuse stage's ICP from
a prediction that is wrong along the axis and across it, as the IMU's would be.
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import X
from hybridnav.datasets.geometry import invert_T, make_T
from hybridnav.datasets.simulate.navigation import laser_models
from hybridnav.datasets.simulate.navigation_options import navigation_config
from hybridnav.datasets.simulate.scene import build_scene
from hybridnav.datasets.simulate.sensors_render import render_scans
from hybridnav.datasets.simulate.trajectory import StaticTrajectory
from hybridnav.stages.fuse.config import ScanMatchSettings
from hybridnav.stages.fuse.scanmatch import (
    between_factor,
    level_frame,
    match_scans,
    planar_scan,
)

STEP_M = 0.5
PREDICTION_ERROR = np.array([0.3, 0.08])
"""The prediction's error of the second pose, along the axis and across it, m."""
PREDICTION_SIGMA = np.array([0.02, 0.02, 0.02, 0.4, 0.4, 0.1])
"""The prediction's sigma (rot, trans), enough to cover its error."""


@pytest.fixture(scope="module")
def tunnel():
    return build_scene("tunnel", np.random.default_rng(2), 20.0)


def _scans(tunnel, noise_free: bool):
    """Two scans 0.5 m apart along the tunnel's axis (x), their level frames on the body,
    and the true relative motion of the bodies."""
    config = navigation_config(scene="tunnel", noise_free=noise_free)
    model = laser_models(config)["scan0"]
    cfg = model.config
    poses = [make_T(np.eye(3), np.array([x, 0.2, 0.9])) for x in (100.0, 100.0 + STEP_M)]
    rng = np.random.default_rng(7)
    out = []
    for T_W_B in poses:
        traj = StaticTrajectory(T_W_B[:3, :3], T_W_B[:3, 3])
        ranges = render_scans(tunnel, traj, model, np.zeros(1), rng)[0].astype(float)
        ok = np.isfinite(ranges)
        angles = cfg.angles[ok]
        points_L = np.column_stack(
            [ranges[ok] * np.cos(angles), ranges[ok] * np.sin(angles), np.zeros(ok.sum())]
        )
        T_L_F = level_frame(T_W_B[:3, :3] @ model.T_B_L[:3, :3])
        out.append((planar_scan(points_L @ T_L_F[:3, :3]), model.T_B_L @ T_L_F))
    return out, poses


def _match(tunnel, noise_free: bool, ratio: float | None):
    ((a, T_B_Fa), (b, T_B_Fb)), poses = _scans(tunnel, noise_free)
    T_true = invert_T(poses[0]) @ poses[1]
    T_pred = T_true.copy()
    T_pred[:2, 3] += PREDICTION_ERROR
    init = invert_T(T_B_Fa) @ T_pred @ T_B_Fb
    settings = ScanMatchSettings(degenerate_ratio=ratio)
    match = match_scans(a, b, init, settings)
    assert not isinstance(match, str), match
    return match, T_B_Fa, T_B_Fb, T_true, T_pred


def test_a_noise_free_tunnel_match_constrains_only_across_the_axis(tunnel):
    match, T_B_Fa, T_B_Fb, T_true, T_pred = _match(
        tunnel, True, ScanMatchSettings().degenerate_ratio
    )
    assert match.degenerate and match.dropped.shape[0] == 1
    # The level frame's axes in the body (the laser is mounted with a 1° yaw).
    R_F_B = T_B_Fa[:3, :3].T
    axis, across = R_F_B @ [1.0, 0.0, 0.0], R_F_B @ [0.0, 1.0, 0.0]
    info_t = match.information[3:6, 3:6]
    along_info, across_info = axis @ info_t @ axis, across @ info_t @ across
    assert along_info < 1e-9 * across_info
    full = _match(tunnel, True, None)[0]
    full_across = across @ full.information[3:6, 3:6] @ across
    assert across_info == pytest.approx(full_across, rel=0.05)
    assert across_info > 1.0 / 0.02**2, "lateral sigma below 2 cm"
    # The match moves the prediction across the axis onto the truth, not along it.
    T_meas_B = T_B_Fa @ match.T_t_s @ invert_T(T_B_Fb)
    assert T_meas_B[1, 3] == pytest.approx(T_true[1, 3], abs=0.01)
    assert T_meas_B[0, 3] == pytest.approx(T_pred[0, 3], abs=0.01)


@pytest.mark.parametrize("noise_free", [True, False])
def test_a_degenerate_match_never_makes_the_estimate_worse_than_the_prediction(tunnel, noise_free):
    """The prediction and the match fused in a two-pose graph: the fused pose is no farther
    from the truth along the axis than the prediction, and closer across it."""
    match, T_B_Fa, T_B_Fb, T_true, T_pred = _match(
        tunnel, noise_free, ScanMatchSettings().degenerate_ratio
    )
    assert match.degenerate
    graph = gtsam.NonlinearFactorGraph()
    graph.add(
        gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1e-6))
    )
    pred_noise = gtsam.noiseModel.Diagonal.Sigmas(PREDICTION_SIGMA)
    graph.add(gtsam.BetweenFactorPose3(X(0), X(1), gtsam.Pose3(T_pred), pred_noise))
    graph.add(between_factor(match, X(0), X(1), T_B_Fa, T_B_Fb, 1.345))
    values = gtsam.Values()
    values.insert(X(0), gtsam.Pose3())
    values.insert(X(1), gtsam.Pose3(T_pred))
    fused = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize().atPose3(X(1)).matrix()
    err_fused = np.abs(fused[:2, 3] - T_true[:2, 3])
    err_pred = np.abs(T_pred[:2, 3] - T_true[:2, 3])
    assert err_fused[0] <= err_pred[0] + 1e-3
    assert err_fused[1] < 0.2 * err_pred[1]

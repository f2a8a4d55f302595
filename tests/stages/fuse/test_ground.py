"""Ground factors from a vertical laser: the line fit, the residual's Jacobians, a solve."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import G, X
from gtsam.utils.numerical_derivative import numericalDerivative21, numericalDerivative22
from hybridnav.stages.fuse.config import GroundSettings
from hybridnav.stages.fuse.ground import GroundLine, fit_ground_line, ground_factor, ground_residual

SETTINGS = GroundSettings()
SIGMA = 0.01
T_B_L = np.array(  # the simulated rig's scan1: scan plane = body y-z, laser x up
    [[0.0, 0.0, -1.0, 0.0], [0.0, 1.0, 0.0, 0.0], [1.0, 0.0, 0.0, 0.9], [0.0, 0.0, 0.0, 1.0]]
)


def _scan(R_W_B: np.ndarray, body_z: float, wall_y: float, seed: int) -> np.ndarray:
    """Laser-frame points of a 270° scan over flat ground (z = 0) beside a wall at y = wall_y,
    the body at (0, 0, body_z)."""
    rng = np.random.default_rng(seed)
    angles = np.linspace(-0.75 * np.pi, 0.75 * np.pi, 1081)
    d_L = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
    d_W = d_L @ (R_W_B @ T_B_L[:3, :3]).T
    o_W = R_W_B @ T_B_L[:3, 3] + [0.0, 0.0, body_z]
    t_ground = np.where(d_W[:, 2] < -1e-6, -o_W[2] / np.minimum(d_W[:, 2], -1e-6), np.inf)
    t_wall = np.where(d_W[:, 1] > 1e-6, (wall_y - o_W[1]) / np.maximum(d_W[:, 1], 1e-6), np.inf)
    r = np.minimum(t_ground, t_wall)
    keep = r < 30.0
    r = r[keep] + rng.normal(scale=SIGMA, size=keep.sum())
    return d_L[keep] * r[:, None]


def test_line_lies_on_the_ground_and_ignores_the_wall():
    """The laser 1.2 m up, a wall 2 m to the left: inside the 70° cone, off the line."""
    R_W_B = gtsam.Rot3.Ypr(0.4, 0.01, 0.03).matrix()
    line = fit_ground_line(_scan(R_W_B, 0.3, 2.0, seed=1), T_B_L, R_W_B, SIGMA, SETTINGS)
    assert isinstance(line, GroundLine), line
    centroid_W = R_W_B @ line.centroid_B + [0.0, 0.0, 0.3]
    assert abs(centroid_W[2]) < 3e-3  # on the ground, not pulled up by the wall
    tilt = np.degrees(np.arcsin(abs((R_W_B @ line.direction_B)[2])))
    assert tilt < 0.2
    assert line.inliers > 100
    assert SETTINGS.min_sigma_m <= line.sigma_m < 0.01


def test_a_horizontal_laser_sees_no_ground():
    level = np.eye(4)
    level[2, 3] = 0.35
    points = np.column_stack([np.cos(np.linspace(-2, 2, 500)), np.sin(np.linspace(-2, 2, 500))])
    points = np.column_stack([points * 8.0, np.zeros(500)])
    reason = fit_ground_line(points, level, np.eye(3), SIGMA, SETTINGS)
    assert isinstance(reason, str) and "ground" in reason


def _line(seed: int) -> GroundLine:
    rng = np.random.default_rng(seed)
    u = rng.normal(size=3)
    return GroundLine(rng.normal(size=3), u / np.linalg.norm(u), 0.004, 0.003, 50)


@pytest.mark.parametrize("seed", range(4))
def test_jacobians_match_numerical_derivatives(seed: int):
    rng = np.random.default_rng(100 + seed)
    pose = gtsam.Pose3(gtsam.Rot3.Expmap(rng.normal(size=3)), rng.normal(scale=3.0, size=3))
    plane = gtsam.OrientedPlane3(gtsam.Unit3(rng.normal(size=3)), float(rng.normal()))
    line = _line(seed)
    e, H_pose, H_plane = ground_residual(pose, plane, line, jacobians=True)

    def f(p: gtsam.Pose3, q: gtsam.OrientedPlane3) -> np.ndarray:
        return ground_residual(p, q, line)[0]

    np.testing.assert_allclose(H_pose, numericalDerivative21(f, pose, plane), atol=1e-7)
    np.testing.assert_allclose(H_plane, numericalDerivative22(f, pose, plane), atol=1e-7)
    assert np.linalg.norm(e) > 1e-3


def test_ground_factors_recover_the_height_a_loose_prior_leaves_free():
    """Poses known in x, y and yaw only (as scan matching knows them) are pulled to the
    height and roll their ground lines give, through one plane landmark."""
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    loose = gtsam.noiseModel.Diagonal.Sigmas(np.array([100.0, 100.0, 1e-3, 1e-3, 1e-3, 100.0]))
    graph.add(
        gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), gtsam.noiseModel.Isotropic.Sigma(6, 1e-4))
    )
    for k in range(5):
        truth = gtsam.Pose3(gtsam.Rot3.Yaw(0.3 * k), np.array([2.0 * k, k**2 * 0.3, 0.0]))
        guess = gtsam.Pose3(
            gtsam.Rot3.Ypr(0.3 * k, 0.0, 0.02), truth.translation() + np.array([0.0, 0.0, 0.3])
        )
        if k:
            graph.add(gtsam.PriorFactorPose3(X(k), guess, loose))
        values.insert(X(k), guess if k else truth)
        ground_B = np.array([0.0, 0.0, -0.9])  # ground 0.9 m under the body, line across
        graph.add(
            ground_factor(
                X(k), G(0), GroundLine(ground_B, np.array([0.0, 1.0, 0.0]), 0.002, 0.002, 50), 1.345
            )
        )
    values.insert(G(0), gtsam.OrientedPlane3(gtsam.Unit3(np.array([0.0, 0.0, 1.0])), 0.5))
    graph.add(
        gtsam.OrientedPlane3DirectionPrior(
            G(0), np.array([0.0, 0.0, 1.0, 0.0]), gtsam.noiseModel.Isotropic.Sigma(2, 0.05)
        )
    )
    result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
    for k in range(1, 5):
        pose = result.atPose3(X(k))
        assert abs(pose.translation()[2]) < 5e-3
        assert abs(pose.rotation().roll()) < 1e-3

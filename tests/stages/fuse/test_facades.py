"""Facade lines for the roll: found in both lasers' scans of two walls, the residual that
sees the roll and neither the pitch nor the yaw, and its Jacobian."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import X
from gtsam.utils.numerical_derivative import numericalDerivative11
from hybridnav.stages.fuse.config import FacadeSettings
from hybridnav.stages.fuse.facades import (
    FacadeLine,
    facade_factor,
    facade_lines,
    facade_residual,
)
from scipy.spatial.transform import Rotation

T_B_G = np.eye(4)
T_B_G[:3, :3] = [[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]]
T_B_G[:3, 3] = [0.0, 0.0, 0.9]
"""The simulated rig's vertical laser: scan plane across the body, x up."""
T_B_L = np.eye(4)
T_B_L[:3, :3] = Rotation.from_euler("y", 2.2, degrees=True).as_matrix()
T_B_L[:3, 3] = [0.25, 0.0, 0.35]
"""A horizontal laser tilted 2.2°, like the demo's."""
WALLS = (4.0, -5.0)
"""Two facades along the world x axis, at y = +4 m and y = -5 m."""
CAR = (3.0, (-1.0, 1.5))
"""A parked car's side at y = 3 m, from x = -1 to 1.5 m, up to 1.45 m high."""


def scan(T_W_S: np.ndarray, noise: float, rng: np.random.Generator) -> np.ndarray:
    """Ray-cast a 270° scan of 1081 beams onto the walls and the car's side: points in the
    scan's frame."""
    angles = np.linspace(-0.75 * np.pi, 0.75 * np.pi, 1081)
    rays_S = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
    o, d = T_W_S[:3, 3], rays_S @ T_W_S[:3, :3].T
    best = np.full(angles.size, np.inf)
    for y in (*WALLS, CAR[0]):
        with np.errstate(divide="ignore", invalid="ignore"):
            t = (y - o[1]) / d[:, 1]
            hit = o + t[:, None] * d
        ok = (t > 0) & (hit[:, 2] > 0.0) & (hit[:, 2] < 25.0)
        if y == CAR[0]:
            ok &= (hit[:, 0] > CAR[1][0]) & (hit[:, 0] < CAR[1][1]) & (hit[:, 2] < 1.45)
        best = np.where(ok & (t < best), t, best)
    r = best[np.isfinite(best) & (best < 30.0)]
    r = r + rng.normal(0.0, noise, r.size)
    return rays_S[np.isfinite(best) & (best < 30.0)] * r[:, None]


def pose(roll: float = 0.0, pitch: float = 0.0, yaw: float = 0.0) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("zyx", [yaw, pitch, roll]).as_matrix()
    T[:3, 3] = [0.0, 0.0, 0.0]
    return T


def lines_at(T_W_B: np.ndarray, noise: float = 0.0, seed: int = 0):
    rng = np.random.default_rng(seed)
    points_G = scan(T_W_B @ T_B_G, noise, rng)
    points_L = scan(T_W_B @ T_B_L, noise, rng)
    return facade_lines(points_G, T_B_G, points_L, T_B_L, T_W_B[:3, :3], 0.01, FacadeSettings())


def residual(R_W_B: np.ndarray, line: FacadeLine) -> float:
    return facade_residual(gtsam.Rot3(R_W_B), line)[0]


def test_both_facades_are_found_and_lie_in_their_walls() -> None:
    T = pose(roll=0.01, pitch=-0.02, yaw=0.3)
    lines = lines_at(T)
    assert len(lines) == 2
    for line in lines:
        assert abs(residual(T[:3, :3], line)) < 1e-6
        # the horizontal line runs along the wall (the car's side is off it)
        v_W = T[:3, :3] @ line.v_B
        assert abs(v_W[1]) < 1e-3


@pytest.mark.parametrize("axis", ["x", "y", "z"])
def test_the_residual_sees_the_roll_only(axis: str) -> None:
    """Rotating the body about its forward axis (along the walls) moves the cut out of its
    wall; about the axis across them (pitch) or the vertical (yaw) it does not."""
    T = pose(yaw=0.0)
    lines = lines_at(T)
    turn = Rotation.from_rotvec(1e-3 * np.eye(3)["xyz".index(axis)]).as_matrix()
    e = [residual(T[:3, :3] @ turn, line) for line in lines]
    if axis == "x":
        assert all(abs(abs(v) - 1e-3) < 2e-5 for v in e)
    else:
        assert all(abs(v) < 2e-5 for v in e)


@pytest.mark.parametrize("seed", range(4))
def test_the_jacobian_matches_numerical_derivatives(seed: int) -> None:
    """The analytic 1×6 Jacobian against GTSAM's numerical one on the Pose3 tangent, at
    attitudes away from the lines' own (the linearisation point of a solve)."""
    rng = np.random.default_rng(seed)
    lines = lines_at(pose(roll=0.01, pitch=-0.02, yaw=0.3), noise=0.01, seed=seed)
    T = gtsam.Pose3(gtsam.Rot3.Ypr(*rng.uniform(-0.3, 0.3, 3)), rng.normal(size=3))
    for line in lines:
        _, H = facade_residual(T.rotation(), line, jacobian=True)

        def e(x: gtsam.Pose3, line: FacadeLine = line) -> np.ndarray:
            return np.array([facade_residual(x.rotation(), line)[0]])

        np.testing.assert_allclose(H, numericalDerivative11(e, T), atol=1e-8)
        assert np.all(H[0, 3:] == 0.0)


def test_noisy_lines_claim_about_their_error() -> None:
    """With 10 mm range noise the lines' residual at the true attitude is within a few of
    their sigmas (floored at 0.5 mrad)."""
    T = pose(roll=0.004, pitch=0.01, yaw=-0.7)
    errors, sigmas = [], []
    for seed in range(10):
        for line in lines_at(T, noise=0.01, seed=seed):
            errors.append(residual(T[:3, :3], line))
            sigmas.append(line.sigma_rad)
    z = np.array(errors) / np.array(sigmas)
    assert len(z) >= 18
    assert np.sqrt(np.mean(z**2)) < 2.0


def test_the_factor_corrects_a_roll() -> None:
    """Started 3 mrad off in roll with a loose prior, the facades pull the pose to the true
    roll; the other directions stay where the prior holds them."""
    T = pose(roll=0.002, pitch=0.005, yaw=0.4)
    lines = lines_at(T, noise=0.01, seed=3)
    graph = gtsam.NonlinearFactorGraph()
    off = gtsam.Pose3(T).compose(gtsam.Pose3(gtsam.Rot3.Rx(0.003), np.zeros(3)))
    sigmas = np.array([0.1, 0.1, 0.1, 1.0, 1.0, 1.0])
    graph.add(gtsam.PriorFactorPose3(X(0), off, gtsam.noiseModel.Diagonal.Sigmas(sigmas)))
    for line in lines:
        graph.add(facade_factor(X(0), line, 1.345))
    values = gtsam.Values()
    values.insert(X(0), off)
    result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize().atPose3(X(0))
    roll_error = gtsam.Pose3(T).between(result).rotation().ypr()[2]
    assert abs(roll_error) < 0.3 * 0.003

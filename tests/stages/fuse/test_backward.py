"""The backward pass brings keyframes a fixed-lag smoother let go to the full-session answer.

A chain of odometry steps with a fix at each end that disagree by metres: the
fixed-lag smoother can only move the last window onto the final fix, the
keyframes that left before it keep their dead-reckoned places.  Smoothed back,
they must agree with Levenberg–Marquardt over the whole graph, and so must their
covariances (the chain is almost linear, so the pass is almost exact).
"""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import X
from hybridnav.stages.fuse.backward import BackwardPass
from hybridnav.stages.fuse.config import SolverSettings
from hybridnav.stages.fuse.solver import IncrementalSolver

N, LAG = 30, 5.0
ODOMETRY = gtsam.noiseModel.Diagonal.Sigmas(np.array([0.01, 0.01, 0.01, 0.1, 0.1, 0.1]))
FIX = gtsam.noiseModel.Isotropic.Sigma(6, 0.01)
END = gtsam.Pose3(gtsam.Rot3.Yaw(0.05), np.array([N - 1 + 2.0, 3.0, 0.0]))
"""The final fix: 2 m ahead of and 3 m beside where the odometry alone ends."""


@pytest.fixture(scope="module")
def run():
    rng = np.random.default_rng(3)
    steps = [
        gtsam.Pose3(
            gtsam.Rot3.Yaw(rng.normal(0, 0.01)), np.array([1.0, 0, 0]) + rng.normal(0, 0.1, 3)
        )
        for _ in range(N)
    ]
    solver = IncrementalSolver(SolverSettings(fixed_lag_s=LAG), "QR")
    backward = BackwardPass(with_imu=False)
    full, initial = gtsam.NonlinearFactorGraph(), gtsam.Values()
    states: dict[int, tuple] = {}
    first = 0
    for k in range(N):
        graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
        guess = gtsam.Pose3() if k == 0 else states[k - 1][0].compose(steps[k])
        values.insert(X(k), guess)
        initial.insert(X(k), guess)
        if k == 0:
            graph.add(gtsam.PriorFactorPose3(X(0), gtsam.Pose3(), FIX))
        else:
            graph.add(gtsam.BetweenFactorPose3(X(k - 1), X(k), steps[k], ODOMETRY))
        if k == N - 1:
            graph.add(gtsam.PriorFactorPose3(X(k), END, FIX))
        full.push_back(graph)
        while first < k - LAG:
            joint = solver.joint_marginal([X(first), X(first + 1)])
            backward.depart(first, states[first], states[first + 1], joint)
            first += 1
        solver.update(graph, values, {X(k): float(k)})
        estimate = solver.estimate()
        for i in range(first, k + 1):
            states[i] = (estimate.atPose3(X(i)), np.zeros(3), gtsam.imuBias.ConstantBias())
    kept = solver.joint_marginal([X(first)])
    smoothed, covs = backward.smooth([states[i] for i in range(first + 1)], first, kept)
    batch = gtsam.LevenbergMarquardtOptimizer(full, initial).optimize()
    return first, states, smoothed, covs, batch, gtsam.Marginals(full, batch)


def _offsets(poses, batch) -> np.ndarray:
    return np.array(
        [
            np.linalg.norm(p[0].translation() - batch.atPose3(X(i)).translation())
            for i, p in enumerate(poses)
        ]
    )


def test_departed_keyframes_are_far_off_without_it(run):
    first, states, _, _, batch, _ = run
    assert first > N // 2
    assert _offsets([states[i] for i in range(first)], batch).max() > 1.0


def test_departed_keyframes_agree_with_the_batch_solution(run):
    _, _, smoothed, _, batch, _ = run
    assert _offsets(smoothed, batch).max() < 0.02


def test_departed_covariances_agree_with_the_batch_marginals(run):
    _, _, _, covs, _, marginals = run
    for i, P in enumerate(covs):
        truth = np.sqrt(np.diag(marginals.marginalCovariance(X(i))))
        np.testing.assert_allclose(np.sqrt(np.diag(P)), truth, rtol=0.03)

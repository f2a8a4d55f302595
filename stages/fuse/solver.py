"""Solving the graph: incremental iSAM2 (or a fixed-lag smoother), batch LM, marginals.

GTSAM reports an unsolvable linear system as a ``RuntimeError`` whose text
names the variable ("Indeterminate linear system detected while working near
variable ... (Symbol: x12)").  ``solve_error`` turns it into a ``FusionError``
naming the keyframe, its time and the likely cause, so that a user sees
"keyframe 12 at t=... : pose not constrained (no IMU data and no matched
scan)" instead of a traceback.
"""

from __future__ import annotations

import re
from collections.abc import Sequence

import gtsam
import numpy as np
from hybridnav.datasets.errors import FusionError
from hybridnav.stages.fuse.config import SolverSettings

_KEY = re.compile(r"variable\s+(\d+)")
_CAUSES = {
    "x": "pose not constrained (a keyframe without IMU factor, matched scan or GNSS fix?)",
    "v": "velocity not constrained (IMU factors missing around it?)",
    "b": "IMU bias not constrained (IMU factors missing around it?)",
    "l": "landmark seen from one direction only (bearing and range degenerate?)",
}


def solve_error(exc: Exception, keyframe_t_ns: Sequence[int]) -> FusionError:
    """A ``FusionError`` naming the keyframe (or landmark) near which GTSAM gave up."""
    text = str(exc)
    match = _KEY.search(text)
    if "ndeterminant" not in text and "ndeterminate" not in text:
        return FusionError(f"the graph could not be solved: {text.strip().splitlines()[0]}")
    if match is None:
        return FusionError("indeterminate linear system (no variable named by GTSAM)")
    symbol = gtsam.Symbol(int(match.group(1)))
    kind, index = chr(symbol.chr()), int(symbol.index())
    cause = _CAUSES.get(kind, "variable not constrained")
    if kind in "xvb" and index < len(keyframe_t_ns):
        where = f"keyframe {index} (t = {keyframe_t_ns[index] * 1e-9:.3f} s, key {kind}{index})"
    else:
        where = f"variable {kind}{index}"
    return FusionError(f"indeterminate linear system near {where}: {cause}")


class IncrementalSolver:
    """iSAM2, or GTSAM's IncrementalFixedLagSmoother when a lag is configured."""

    def __init__(self, settings: SolverSettings, factorization: str) -> None:
        params = gtsam.ISAM2Params()
        params.setRelinearizeThreshold(settings.relinearize_threshold)
        params.relinearizeSkip = settings.relinearize_skip
        params.setFactorization(factorization)
        self.fixed_lag = settings.fixed_lag_s is not None and settings.method == "isam2"
        if self.fixed_lag:
            self.smoother = gtsam.IncrementalFixedLagSmoother(settings.fixed_lag_s, params)
        else:
            self.isam = gtsam.ISAM2(params)

    def update(
        self, factors: gtsam.NonlinearFactorGraph, values: gtsam.Values, stamps: dict[int, float]
    ) -> None:
        """Add new factors and variables (raises ``RuntimeError`` from GTSAM when singular)."""
        if self.fixed_lag:
            timestamps = gtsam.FixedLagSmootherKeyTimestampMap()
            for key, t in stamps.items():
                timestamps.insert((key, t))
            self.smoother.update(factors, values, timestamps)
        else:
            self.isam.update(factors, values)

    def converge(self, updates: int) -> None:
        """A few updates without new factors, relinearising every variable whatever the
        threshold: during the pass small changes are left linearised for speed, at the end
        the answer must be the converged one (what a batch solve would give)."""
        for _ in range(updates):
            if self.fixed_lag:
                self.smoother.update()
            else:
                self.isam.update(
                    gtsam.NonlinearFactorGraph(), gtsam.Values(), [], None, None, None, True
                )

    def estimate(self) -> gtsam.Values:
        """Current estimate of every variable still held (all of them for iSAM2)."""
        return (
            self.smoother.calculateEstimate() if self.fixed_lag else self.isam.calculateEstimate()
        )

    def pose(self, key: int) -> gtsam.Pose3:
        if self.fixed_lag:
            return self.smoother.calculateEstimatePose3(key)
        return self.isam.calculateEstimatePose3(key)

    def vector(self, key: int) -> np.ndarray:
        if self.fixed_lag:
            return self.smoother.calculateEstimateVector(key)
        return self.isam.calculateEstimateVector(key)

    def bias(self, key: int) -> gtsam.imuBias.ConstantBias:
        if self.fixed_lag:
            return self.smoother.calculateEstimateConstantBias(key)
        return self.isam.calculateEstimateConstantBias(key)

    def point(self, key: int) -> np.ndarray:
        if self.fixed_lag:
            return self.smoother.calculateEstimatePoint3(key)
        return self.isam.calculateEstimatePoint3(key)

    def marginal(self, key: int) -> np.ndarray:
        """Marginal covariance of one variable (tangent space, body frame for poses)."""
        if self.fixed_lag:
            return np.asarray(self.smoother.marginalCovariance(key))
        return np.asarray(self.isam.marginalCovariance(key))

    def holds(self, key: int) -> bool:
        """Whether the solver has the variable (an update has added it)."""
        isam = self.smoother.getISAM2() if self.fixed_lag else self.isam
        return bool(isam.valueExists(key))

    def joint_marginal(self, keys: list[int]) -> np.ndarray:
        """Joint marginal covariance of ``keys``, blocks in their order."""
        isam = self.smoother.getISAM2() if self.fixed_lag else self.isam
        joint = isam.jointMarginalCovariance(keys)
        return np.block([[np.asarray(joint.at(a, b)) for b in keys] for a in keys])


def batch_solve(
    graph: gtsam.NonlinearFactorGraph,
    initial: gtsam.Values,
    settings: SolverSettings,
    factorization: str,
) -> gtsam.Values:
    """Levenberg–Marquardt over the whole graph, from the initial guesses."""
    params = gtsam.LevenbergMarquardtParams()
    params.setMaxIterations(settings.max_iterations)
    params.setLinearSolverType(
        "MULTIFRONTAL_QR" if factorization == "QR" else "MULTIFRONTAL_CHOLESKY"
    )
    params.setRelativeErrorTol(1e-7)
    params.setAbsoluteErrorTol(1e-9)
    return gtsam.LevenbergMarquardtOptimizer(graph, initial, params).optimize()


def batch_marginals(
    graph: gtsam.NonlinearFactorGraph, result: gtsam.Values, keys: Sequence[int]
) -> np.ndarray:
    """Marginal covariances of ``keys`` after a batch solve (raises when singular)."""
    marginals = gtsam.Marginals(graph, result)
    return np.stack([np.asarray(marginals.marginalCovariance(k)) for k in keys])

"""Laser odometry: the horizontal laser's scan matched keyframe to keyframe, as between factors.

At keyframe k the de-skewed scan is put in its level frame and matched to the
previous keyframe's scan (ICP, ``scanmatch.py``), starting from the
IMU-predicted relative motion → a between-pose factor, unless ICP moved that
motion farther than ICP and the prediction can both be wrong (the prediction
gate); then to the scans of a few keyframes before that (``older_keyframes``),
each started from the chain of matches in between.
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import gtsam
import numpy as np
from gtsam.symbol_shorthand import V, X
from hybridnav.datasets.geometry import invert_T
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.graph import FusionGraph
from hybridnav.stages.fuse.laser import DeskewedScan
from hybridnav.stages.fuse.motion import MotionModel
from hybridnav.stages.fuse.scanmatch import (
    KeyframeMatch,
    PlanarScan,
    ScanMatch,
    between_factor,
    level_frame,
    match_scans,
    planar_scan,
    prediction_chi2,
)
from hybridnav.stages.fuse.solver import IncrementalSolver


@dataclass
class _KeyframeScan:
    k: int
    scan: PlanarScan
    T_B_F: np.ndarray
    """Where the scan's level frame was on the body (by the keyframe's predicted attitude)."""
    to_previous: tuple[np.ndarray, np.ndarray] | None = None
    """The accepted match to the previous keyframe's scan, ``T_Fprev_F`` and its 6×6
    covariance (left, in Fprev): the links of the chain that predicts older matches."""


class LaserOdometry:
    """Scan-matching factors between the latest keyframes' scans of one laser at ``T_B_L``."""

    def __init__(self, T_B_L: np.ndarray, config: FuseConfig) -> None:
        self.T_B_L, self.config = T_B_L, config
        self.recent: list[_KeyframeScan] = []
        """The latest keyframes' scans, newest first (the previous one and older ones)."""
        self.matches: list[KeyframeMatch] = []
        """Accepted scan matches."""
        self.refused: list[KeyframeMatch] = []
        """Matches the prediction gate refused: the laser clock check reads them too (a late
        laser's matches are the ones that contradict the IMU)."""

    def on_keyframe(
        self,
        k: int,
        t_ns: int,
        scan: DeskewedScan,
        motion: MotionModel,
        pose_k: gtsam.Pose3,
        graph: FusionGraph,
        solver: IncrementalSolver,
    ) -> None:
        """Match keyframe k's scan to the previous and older keyframes' scans."""
        T_L_F = level_frame(pose_k.rotation().matrix() @ self.T_B_L[:3, :3])
        points_F = scan.points_L @ T_L_F[:3, :3]
        current = _KeyframeScan(k, planar_scan(points_F), self.T_B_L @ T_L_F)
        self._match(current, t_ns, motion, pose_k, graph, solver)
        self._match_older(current, graph)
        keep = self.config.scan_matching.older_keyframes + 1
        self.recent = [current, *self.recent][:keep]

    def _match(
        self,
        current: _KeyframeScan,
        t_ns: int,
        motion: MotionModel,
        pose_k: gtsam.Pose3,
        graph: FusionGraph,
        solver: IncrementalSolver,
    ) -> None:
        prev, k = (self.recent[0] if self.recent else None), current.k
        if prev is None or prev.k != k - 1 or motion.state is None:
            if k > 0:
                graph.skip("scan_matching", "previous keyframe has no scan")
            return
        T_ab = motion.state.pose().between(pose_k).matrix()
        init = invert_T(prev.T_B_F) @ T_ab @ current.T_B_F
        match = match_scans(prev.scan, current.scan, init, self.config.scan_matching)
        if isinstance(match, str):
            graph.skip("scan_matching", match)
            return
        factor, entry = self._factor(match, prev, current)
        dt = (t_ns - motion.t_ns) * 1e-9
        if self._against_prediction(k, match, init, dt, prev.T_B_F, motion, solver):
            graph.skip("scan_matching", "ICP correction inconsistent with the IMU prediction")
            self.refused.append(entry)
            return
        graph.add("scan_matching", factor)
        self.matches.append(entry)
        current.to_previous = (match.T_t_s, match.covariance)

    def _factor(
        self, match: ScanMatch, target: _KeyframeScan, source: _KeyframeScan
    ) -> tuple[gtsam.BetweenFactorPose3, KeyframeMatch]:
        """The between factor of a match, and its entry in ``matches`` (in the laser frame)."""
        factor = between_factor(
            match,
            X(target.k),
            X(source.k),
            target.T_B_F,
            source.T_B_F,
            self.config.scan_matching.huber_k,
        )
        T_L = invert_T(self.T_B_L) @ factor.measured().matrix() @ self.T_B_L
        entry = KeyframeMatch(target.k, source.k, T_L, match.fitness, match.rmse_m, match.dropped)
        return factor, entry

    def _match_older(self, current: _KeyframeScan, graph: FusionGraph) -> None:
        """Match the scan to the older keyframes' scans in ``recent``, nearest first, while
        ICP accepts them within ``max_older_m``.  A chain of consecutive matches adds up
        their errors; a match across it does not.  Each ICP starts from the chain of
        accepted matches in between (refined already, so the Cauchy ICP alone) and is
        refused when it moves that chain farther than both can be wrong
        (``prediction_gate_chi2``, with the chain's covariance: its matches' covariances
        carried through the transforms after them)."""
        if current.to_previous is None:
            return
        settings = self.config.scan_matching
        limit = settings.prediction_gate_chi2
        init, cov = current.to_previous
        for newer, older in pairwise(self.recent):
            if newer.to_previous is None:
                return
            T_step, cov_step = newer.to_previous
            Ad = gtsam.Pose3(T_step).AdjointMap()
            init, cov = T_step @ init, cov_step + Ad @ cov @ Ad.T
            if np.hypot(*init[:2, 3]) > settings.max_older_m:
                return
            match = match_scans(older.scan, current.scan, init, settings, least_squares_first=False)
            if isinstance(match, str):
                return
            if limit is not None and prediction_chi2(match, init, cov[3:5, 3:5]) > limit:
                graph.skip("scan_matching", "match to an older scan inconsistent with the chain")
                continue
            factor, entry = self._factor(match, older, current)
            graph.add("scan_matching", factor)
            self.matches.append(entry)

    def _against_prediction(
        self,
        k: int,
        match: ScanMatch,
        init: np.ndarray,
        dt: float,
        T_B_F: np.ndarray,
        motion: MotionModel,
        solver: IncrementalSolver,
    ) -> bool:
        """Whether the match moved the predicted motion farther than ICP and the prediction
        can both be wrong (``prediction_gate_chi2``).  The prediction's uncertainty over
        one interval is the previous keyframe's velocity covariance times the interval,
        from the newest of the two keyframes before that the solver holds; without a
        velocity covariance (no IMU, or before the first update) there is no gate.  The
        marginal is only computed when ICP's own covariance would refuse the match."""
        limit = self.config.scan_matching.prediction_gate_chi2
        if limit is None or motion.state is None:
            return False
        if prediction_chi2(match, init, np.zeros((2, 2))) <= limit:
            return False
        held = [V(j) for j in (k - 1, k - 2) if j >= 0 and solver.holds(V(j))]
        if not held:
            return False
        R_W_F = motion.state.pose().rotation().matrix() @ T_B_F[:3, :3]
        cov_v = R_W_F.T @ solver.marginal(held[0]) @ R_W_F
        return prediction_chi2(match, init, dt * dt * cov_v[:2, :2]) > limit

"""What the estimator takes and gives: its inputs, its result, the front-end protocol.

Defined apart from the estimator so that the stage, the evaluation, the KITTI
check and the tests share one definition.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np
from hybridnav.datasets.dataset import ImuArrays
from hybridnav.datasets.gnss import GnssFixes
from hybridnav.datasets.sensors import ImuConfig
from hybridnav.stages.fuse.dynamic_init import EarlyScans
from hybridnav.stages.fuse.graph import FusionGraph
from hybridnav.stages.fuse.initialise import InitialState
from hybridnav.stages.fuse.motion import MotionModel
from hybridnav.stages.fuse.solver import IncrementalSolver


class Frontend(Protocol):
    """What a sensor front end (camera, laser) gives the estimator."""

    def anchor_times(self) -> np.ndarray | None:
        """Times keyframes may fall on (camera frames, scans), or None for any time."""

    def on_keyframe(
        self, k: int, t_ns: int, motion: MotionModel, graph: FusionGraph, solver: IncrementalSolver
    ) -> None:
        """Add this keyframe's factors; ``motion`` predicts poses from keyframe k-1 on."""

    def prepare(self, times: np.ndarray, factorization: str) -> None:
        """The keyframe times (for reading ahead) and the solver's factorisation (smart
        factors must linearise to Jacobians under QR)."""

    def notes(self) -> list[str]:
        """What the front end skipped or assumed."""

    def close(self) -> None:
        """Release threads and files."""


@dataclass(frozen=True)
class FusionInputs:
    """Everything the estimator reads (the stage gathers it from a Dataset)."""

    imu: ImuArrays
    imu_config: ImuConfig
    gravity: float
    gnss: GnssFixes | None = None
    gauge: Callable[[np.ndarray], np.ndarray] | None = None
    """``T_W_B`` at given times, shape (N, 4, 4); its yaw and position at the first keyframe
    fix the world frame (the ground truth, so that outputs share its frame); None: yaw 0 at
    the origin."""
    early_scans: EarlyScans | None = None
    """The front end's laser over the first seconds, for the initialisation in motion."""


@dataclass
class FusionResult:
    """The optimised keyframes, the IMU-rate trajectories and what went into the graph."""

    keyframe_t_ns: np.ndarray
    poses: np.ndarray
    """(N, 4, 4) ``T_W_B`` of the keyframes."""
    velocities: np.ndarray
    biases: np.ndarray
    """(N, 6): accelerometer then gyro bias."""
    covariances: np.ndarray | None
    """(N, 6, 6) marginal covariances of the poses (GTSAM tangent, body frame)."""
    init: InitialState
    counts: dict
    notes: list[str] = field(default_factory=list)
    gnss_used: np.ndarray | None = None
    """Mask over the input fixes: which ones became factors."""
    solver_comparison: dict | None = None
    factorization: str = "QR"
    dense_t_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    """The dense trajectory, kept at ``KEEP_DENSE_EVERY``-th samples and every keyframe (the
    full rate goes to the sinks)."""
    dense_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    imu_only_poses: np.ndarray = field(default_factory=lambda: np.zeros((0, 4, 4)))
    """The IMU-only trajectory at the keyframe times (the full rate goes to the sinks)."""


@dataclass(frozen=True)
class TrajectorySinks:
    """Where the IMU-rate trajectories go, chunk by chunk (e.g. TUM writers)."""

    dense: Callable[[np.ndarray, np.ndarray], None]
    imu_only: Callable[[np.ndarray, np.ndarray], None]


KEEP_DENSE_EVERY = 10
"""Dense samples kept in memory for the metrics and diagnostics (200 Hz -> 20 Hz)."""

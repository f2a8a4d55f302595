"""The factor graph under construction: keys, factors, initial values and their counts.

Keys follow GTSAM's examples (``gtsam.symbol_shorthand``): ``X(k)`` the body
pose ``T_W_B``, ``V(k)`` its velocity in W, ``B(k)`` the IMU bias, at keyframe
k; ``L(j)`` a hybrid landmark in W; ``G(j)`` a ground plane in W.  Every factor
is added through this class with its kind, so the counts in ``fuse_metrics.json``
are those of the graph actually solved, and a factor that could not be made is
counted as skipped with its reason instead of disappearing.
"""

from __future__ import annotations

from collections import Counter

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X
from hybridnav.stages.fuse.initialise import InitialState

FACTOR_KINDS = (
    "prior",
    "imu",
    "gnss",
    "hybrid",
    "bearing",
    "smart",
    "scan_matching",
    "ground",
    "facade",
)


class FusionGraph:
    """Factors and values, split into what the incremental solver has and has not seen yet.

    Args:
        keep_full: also keep the whole graph and every initial value, for a batch
            solve at the end (off for a fixed-lag run, whose memory must stay bounded).
    """

    def __init__(self, keep_full: bool) -> None:
        self.keep_full = keep_full
        self.full = gtsam.NonlinearFactorGraph()
        self.initial = gtsam.Values()
        self.new_factors = gtsam.NonlinearFactorGraph()
        self.new_values = gtsam.Values()
        self.new_stamps: dict[int, float] = {}
        self.keyframe_t_ns: list[int] = []
        self.added: Counter[str] = Counter()
        self.skipped: Counter[str] = Counter()
        self.skip_reasons: Counter[str] = Counter()
        self.degraded: Counter[str] = Counter()

    @property
    def n_keyframes(self) -> int:
        return len(self.keyframe_t_ns)

    def add(self, kind: str, factor: gtsam.NonlinearFactor) -> None:
        """Add one factor of a kind listed in ``FACTOR_KINDS``."""
        if kind not in FACTOR_KINDS:
            raise ValueError(f"unknown factor kind {kind}")
        self.new_factors.add(factor)
        if self.keep_full:
            self.full.add(factor)
        self.added[kind] += 1

    def skip(self, kind: str, reason: str, count: int = 1) -> None:
        """Count factors of ``kind`` that could not be made, and why."""
        if count:
            self.skipped[kind] += count
            self.skip_reasons[f"{kind}: {reason}"] += count

    def degrade(self, kind: str, reason: str) -> None:
        """Count a factor that was kept but weakened (an IMU gap bridged with more noise)."""
        self.degraded[f"{kind}: {reason}"] += 1

    def insert(self, key: int, value: object, t_ns: int) -> None:
        """Initial value of a new variable, stamped with its time (for a fixed-lag smoother)."""
        self.new_values.insert(key, value)
        if self.keep_full:
            self.initial.insert(key, value)
        self.new_stamps[key] = t_ns * 1e-9

    def insert_point(self, key: int, p_W: np.ndarray, t_ns: int) -> None:
        """Initial value of a landmark (a ``Point3``, not a generic vector)."""
        self.new_values.insertPoint3(key, p_W)
        if self.keep_full:
            self.initial.insertPoint3(key, p_W)
        self.new_stamps[key] = t_ns * 1e-9

    def touch(self, key: int, t_ns: int) -> None:
        """A variable seen again: a fixed-lag smoother must keep it at least until ``t_ns``."""
        self.new_stamps[key] = t_ns * 1e-9

    def add_keyframe(
        self,
        t_ns: int,
        pose: gtsam.Pose3,
        velocity: np.ndarray | None,
        bias: gtsam.imuBias.ConstantBias | None,
    ) -> int:
        """A new keyframe with its initial guess; velocity and bias keys only with an IMU."""
        k = self.n_keyframes
        self.keyframe_t_ns.append(int(t_ns))
        self.insert(X(k), pose, t_ns)
        if velocity is not None:
            self.insert(V(k), np.asarray(velocity, dtype=float), t_ns)
        if bias is not None:
            self.insert(B(k), bias, t_ns)
        return k

    def add_priors(self, init: InitialState, with_imu: bool) -> None:
        """Priors that fix the gauge (first pose) and the IMU's initial velocity and bias."""
        self.add(
            "prior",
            gtsam.PriorFactorPose3(
                X(0), init.pose, gtsam.noiseModel.Gaussian.Covariance(init.pose_covariance)
            ),
        )
        if with_imu:
            self.add(
                "prior",
                gtsam.PriorFactorVector(
                    V(0),
                    init.velocity,
                    gtsam.noiseModel.Isotropic.Sigma(3, init.velocity_sigma)
                    if init.velocity_covariance is None
                    else gtsam.noiseModel.Gaussian.Covariance(init.velocity_covariance),
                ),
            )
            self.add(
                "prior",
                gtsam.PriorFactorConstantBias(
                    B(0), init.bias, gtsam.noiseModel.Diagonal.Sigmas(init.bias_sigmas)
                ),
            )

    def pop_new(self) -> tuple[gtsam.NonlinearFactorGraph, gtsam.Values, dict[int, float]]:
        """What the incremental solver has not seen yet; cleared on return."""
        out = (self.new_factors, self.new_values, self.new_stamps)
        self.new_factors = gtsam.NonlinearFactorGraph()
        self.new_values = gtsam.Values()
        self.new_stamps = {}
        return out

    def counts(self) -> dict[str, dict[str, int]]:
        """Added, skipped and weakened factors by kind, with reasons, for the metrics."""
        return {
            "added": {k: int(self.added[k]) for k in FACTOR_KINDS},
            "skipped": {k: int(self.skipped[k]) for k in FACTOR_KINDS},
            "skip_reasons": dict(sorted(self.skip_reasons.items())),
            "degraded": dict(sorted(self.degraded.items())),
        }

"""Rauch–Tung–Striebel backward pass over the keyframes a fixed-lag smoother let go.

A fixed-lag smoother bounds memory by marginalising keyframes older than its lag;
each leaves with the estimate it had then, which knew nothing of the data after
it.  An offline run has the whole session, and what the last seconds tell the
final window about its oldest keyframe also concerns the keyframes before it.
Left alone, the written trajectory is a chain of estimates taken at different
moments (demo session: a 46 mm step across the last window's edge, map 51 mm off
``world.ply`` against 27 mm for iSAM2 over the whole session).

As keyframe k leaves, its state and that of k + 1 are jointly Gaussian in the
smoother; their joint marginal gives the gain G = P(k, k+1) P(k+1)⁻¹.  Once the
last window is solved, from its oldest keyframe back,
``x_k ← x_k ⊞ G (x_{k+1}(smoothed) ⊟ x_{k+1}(as k left))`` and
``P_k ← P_k + G (P_{k+1}(smoothed) − P_{k+1}(as k left)) Gᵀ``.
This is exact for a linear-Gaussian chain in which keyframe k + 1 separates k
from all later data; camera tracks and ground planes also link k to later
keyframes, so here it is the usual approximation.  Memory stays linear in the
keyframes with a small constant (two states, a gain and two covariances each),
like the trajectory itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X

State = tuple[gtsam.Pose3, np.ndarray, gtsam.imuBias.ConstantBias]
"""A keyframe's pose, velocity and IMU bias (zero velocity and bias without the IMU)."""


def state_keys(k: int, with_imu: bool) -> list[int]:
    """The keys of keyframe k's state, in the order of its tangent vector."""
    return [X(k), V(k), B(k)] if with_imu else [X(k)]


def _local(a: State, b: State, with_imu: bool) -> np.ndarray:
    """b ⊟ a in the tangent of a (pose: GTSAM's chart, rotation then translation)."""
    d = a[0].localCoordinates(b[0])
    if not with_imu:
        return d
    return np.concatenate([d, b[1] - a[1], b[2].vector() - a[2].vector()])


def _retract(a: State, d: np.ndarray, with_imu: bool) -> State:
    pose = a[0].retract(d[:6])
    if not with_imu:
        return pose, a[1], a[2]
    bias = a[2].vector() + d[9:15]
    return pose, a[1] + d[6:9], gtsam.imuBias.ConstantBias(bias[:3], bias[3:])


@dataclass(frozen=True)
class _Departure:
    state: State
    covariance: np.ndarray
    next_state: State | None = None
    """None: keyframe k + 1 was not in the smoother yet (a gap in the data longer than the
    lag), so nothing later reaches k through the pass and it keeps its estimate."""
    next_covariance: np.ndarray | None = None
    gain: np.ndarray | None = None


class BackwardPass:
    """Collects each keyframe's departure from the window, then smooths them backward."""

    def __init__(self, with_imu: bool) -> None:
        self.with_imu = with_imu
        self._departed: dict[int, _Departure] = {}

    def depart(
        self, k: int, state: State, next_state: State | None, joint: np.ndarray
    ) -> np.ndarray:
        """Keyframe k leaves with ``state`` while k + 1 is at ``next_state``; ``joint`` is
        their joint marginal covariance (k's tangent first), or k's alone when k + 1 is not
        in the smoother.  Returns k's covariance then."""
        if next_state is None:
            self._departed[k] = _Departure(state, joint)
            return joint
        n = joint.shape[0] // 2
        P, C, Pn = joint[:n, :n], joint[:n, n:], joint[n:, n:]
        gain = np.linalg.solve(Pn, C.T).T
        self._departed[k] = _Departure(state, P, next_state, Pn, gain)
        return P

    def smooth(
        self, states: list[State], first_kept: int, kept_covariance: np.ndarray
    ) -> tuple[list[State], list[np.ndarray]]:
        """States and full covariances of keyframes ``0 .. first_kept - 1`` smoothed back
        from keyframe ``first_kept``, the oldest of the final window (``states[first_kept]``
        and ``kept_covariance`` are its final estimate)."""
        out = list(states)
        covs: list[np.ndarray] = [np.empty(0)] * first_kept + [kept_covariance]
        for k in range(first_kept - 1, -1, -1):
            dep = self._departed[k]
            if dep.next_state is None or dep.gain is None or dep.next_covariance is None:
                out[k], covs[k] = dep.state, dep.covariance
                continue
            d = _local(dep.next_state, out[k + 1], self.with_imu)
            out[k] = _retract(dep.state, dep.gain @ d, self.with_imu)
            P = dep.covariance + dep.gain @ (covs[k + 1] - dep.next_covariance) @ dep.gain.T
            covs[k] = 0.5 * (P + P.T)
        return out[:first_kept], covs[:first_kept]

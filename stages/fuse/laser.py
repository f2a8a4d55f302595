"""Laser scans for the fuse stage: streamed in time order, de-skewed to one instant.

A scan's beams are measured one after the other (``time_increment``), so a
scan taken while driving is bent by the motion.  ``deskew`` moves every beam's
point into the laser frame at one reference time (a keyframe's image time)
using the motion model's body poses at the scan's first and last beam,
interpolated per beam (slerp on rotation, R_a·Exp(α·Log(R_aᵀR_b)), linear on
translation: exact enough over the 20 ms of a scan).  scipy's ``Slerp`` gives the same
to 1e-15 but took 6 ms per 1000-beam scan against 1.5 ms (scipy 1.17).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Iterator
from dataclasses import dataclass

import numpy as np
from hybridnav.datasets.geometry import invert_T
from hybridnav.datasets.records import LaserScan
from hybridnav.stages.fuse.motion import MotionModel
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class DeskewedScan:
    """Valid beams of one scan as points in the laser frame at ``t_ref_ns``."""

    t_ref_ns: int
    points_L: np.ndarray
    """(N, 3), z = 0 up to the de-skewing."""
    beams: np.ndarray
    """Beam index of every point (rows stay in scan order)."""
    ranges: np.ndarray
    scan_index: int


def deskew(scan: LaserScan, motion: MotionModel, T_B_L: np.ndarray, t_ref_ns: int) -> DeskewedScan:
    """Points of ``scan`` in the laser frame at ``t_ref`` (motion compensated from the IMU)."""
    valid = scan.valid
    beams = np.flatnonzero(valid)
    p_L = scan.points_L()
    times = scan.beam_times_ns[beams]
    t_a, t_b = int(scan.t_ns), int(scan.beam_times_ns[-1])
    T_ref_inv = invert_T(motion.pose_at(t_ref_ns).matrix())
    T_a = T_ref_inv @ motion.pose_at(t_a).matrix() @ T_B_L
    if t_b == t_a:
        T_points = np.broadcast_to(T_a, (beams.size, 4, 4))
    else:
        T_b = T_ref_inv @ motion.pose_at(t_b).matrix() @ T_B_L
        alpha = (times - t_a) / (t_b - t_a)
        rotvec = Rotation.from_matrix(T_a[:3, :3].T @ T_b[:3, :3]).as_rotvec()
        R = T_a[:3, :3] @ Rotation.from_rotvec(alpha[:, None] * rotvec).as_matrix()
        t = T_a[:3, 3] + alpha[:, None] * (T_b[:3, 3] - T_a[:3, 3])
        T_points = np.zeros((beams.size, 4, 4))
        T_points[:, :3, :3], T_points[:, :3, 3], T_points[:, 3, 3] = R, t, 1.0
    p_B = np.einsum("nij,nj->ni", T_points[:, :3, :3], p_L) + T_points[:, :3, 3]
    T_L_B = invert_T(T_B_L)
    return DeskewedScan(
        t_ref_ns=int(t_ref_ns),
        points_L=p_B @ T_L_B[:3, :3].T + T_L_B[:3, 3],
        beams=beams,
        ranges=scan.ranges[beams].astype(float),
        scan_index=scan.index,
    )


class ScanCursor:
    """The scan nearest to a time, from a time-ordered stream, holding only a few scans."""

    def __init__(self, scans: Iterator[LaserScan]) -> None:
        self._scans = scans
        self._window: deque[LaserScan] = deque()
        self._done = False

    def _fill_until(self, t_ns: int) -> None:
        while not self._done and (not self._window or self._window[-1].t_ns <= t_ns):
            try:
                self._window.append(next(self._scans))
            except StopIteration:
                self._done = True

    def nearest(self, t_ns: int, tolerance_ns: int) -> LaserScan | None:
        """The scan whose first beam is closest to ``t_ns``, within ``tolerance_ns``; times
        must be asked in increasing order (older scans are dropped)."""
        self._fill_until(t_ns + tolerance_ns)
        while len(self._window) > 1 and self._window[1].t_ns <= t_ns - tolerance_ns:
            self._window.popleft()
        best = min(self._window, key=lambda s: abs(s.t_ns - t_ns), default=None)
        if best is None or abs(best.t_ns - t_ns) > tolerance_ns:
            return None
        return best


def nearest_deskewed(
    cursor: ScanCursor, T_B_S: np.ndarray, t_ns: int, motion: MotionModel, tolerance_ns: int
) -> DeskewedScan | None:
    """The scan nearest ``t_ns`` (within ``tolerance_ns``), de-skewed to it; None when the
    laser has none that close."""
    raw = cursor.nearest(t_ns, tolerance_ns)
    return None if raw is None else deskew(raw, motion, T_B_S, t_ns)

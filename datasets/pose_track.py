"""A trajectory that can be queried at any time: SE(3) interpolation of a TUM file or of
the ground truth (the one interpolation the map stage, the evaluation and the fuse
stage's laser clock check share).

Every laser beam is measured at its own time (``t_scan + i·time_increment``), so
placing a scan in the world needs the body pose at each beam time, not just at the
scan's stamp: this is the scan de-skewing.  Between two poses of the trajectory the
rotation is interpolated on SO(3) by scipy's ``Slerp`` and the position linearly
(the motion over one IMU period is a screw too short for the difference to matter).
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from evo.tools import file_interface
from hybridnav.datasets.errors import StageError
from hybridnav.datasets.geometry import quat_wxyz_to_xyzw
from scipy.spatial.transform import Rotation, Slerp


@dataclass(frozen=True)
class PoseTrack:
    """Poses ``T_W_B`` at increasing times, interpolated in between."""

    t_ns: np.ndarray
    """int64 (N,), strictly increasing."""
    p_W_B: np.ndarray
    """(N, 3)."""
    R_W_B: Rotation
    """N rotations."""

    @classmethod
    def from_arrays(cls, t_ns: np.ndarray, p_W_B: np.ndarray, R_W_B: Rotation) -> PoseTrack:
        """Build a track, keeping the first of any poses with equal timestamps."""
        t_ns = np.asarray(t_ns, dtype=np.int64)
        keep = np.concatenate([[True], np.diff(t_ns) > 0])
        if np.any(np.diff(t_ns[keep]) <= 0):
            raise ValueError("trajectory timestamps are not increasing")
        return cls(t_ns[keep], np.asarray(p_W_B, float)[keep], R_W_B[np.flatnonzero(keep)])

    @classmethod
    def read_tum(cls, path: Path) -> PoseTrack:
        """Read a TUM file (``t x y z qx qy qz qw``, seconds) with evo's reader."""
        if not path.is_file():
            raise StageError(f"{path}: trajectory not found (did the fuse stage run?)")
        traj = file_interface.read_tum_trajectory_file(str(path))
        if traj.num_poses < 2:
            raise StageError(f"{path}: a trajectory needs at least two poses")
        t_ns = np.round(np.asarray(traj.timestamps) * 1e9).astype(np.int64)
        R = Rotation.from_quat(quat_wxyz_to_xyzw(traj.orientations_quat_wxyz))
        try:
            return cls.from_arrays(t_ns, traj.positions_xyz, R)
        except ValueError as exc:
            raise StageError(f"{path}: {exc}") from exc

    @property
    def span_ns(self) -> tuple[int, int]:
        """First and last time of the track."""
        return int(self.t_ns[0]), int(self.t_ns[-1])

    def covers(self, t_ns: np.ndarray) -> np.ndarray:
        """Mask of the times inside the track (no extrapolation is done)."""
        t0, t1 = self.span_ns
        return (t_ns >= t0) & (t_ns <= t1)

    def at(self, t_ns: np.ndarray) -> tuple[Rotation, np.ndarray]:
        """Interpolated ``R_W_B`` and ``p_W_B`` at times inside the track.

        Raises:
            ValueError: a time lies outside the track (check with ``covers`` first).
        """
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if not np.all(self.covers(t_ns)):
            raise ValueError("time outside the trajectory")
        q = (t_ns - self.t_ns[0]).astype(float)
        p = np.column_stack([np.interp(q, self._rel_s, self.p_W_B[:, k]) for k in range(3)])
        return self._slerp(q), p

    def place(self, t_ns: np.ndarray, points_B: np.ndarray) -> np.ndarray:
        """World points ``T_W_B(t_i) · p_B,i``: each body point moved by the pose at its own
        time, with the interpolation of ``at``.

        The same rotations as ``at`` (``Slerp``: ``R_i · exp(α·log(R_i⁻¹R_i+1))``), computed
        on quaternion arrays with numpy: scipy's ``Rotation`` products took a quarter of
        the map stage on 10^5-beam blocks (docs/throughput.md).

        Raises:
            ValueError: a time lies outside the track (check with ``covers`` first).
        """
        t_ns = np.asarray(t_ns, dtype=np.int64)
        if not np.all(self.covers(t_ns)):
            raise ValueError("time outside the trajectory")
        q = (t_ns - self.t_ns[0]).astype(float)
        rel = self._rel_s
        i = np.clip(np.searchsorted(rel, q, side="right") - 1, 0, len(rel) - 2)
        alpha = (q - rel[i]) / (rel[i + 1] - rel[i])
        p = self.p_W_B[i] + alpha[:, None] * (self.p_W_B[i + 1] - self.p_W_B[i])
        step = self._steps[i] * alpha[:, None]
        angle = np.linalg.norm(step, axis=1)
        half = 0.5 * angle
        scale = np.where(angle > 1e-12, np.sin(half) / np.where(angle > 1e-12, angle, 1.0), 0.5)
        dq = np.column_stack([step * scale[:, None], np.cos(half)])
        rot = _quat_multiply(self._quats[i], dq)
        return _quat_rotate(rot, np.asarray(points_B, float)) + p

    @cached_property
    def _quats(self) -> np.ndarray:
        """(N, 4) x, y, z, w of ``R_W_B``."""
        return self.R_W_B.as_quat()

    @cached_property
    def _steps(self) -> np.ndarray:
        """(N − 1, 3) rotation vectors from each pose to the next (body frame)."""
        return (self.R_W_B[:-1].inv() * self.R_W_B[1:]).as_rotvec()

    @cached_property
    def _rel_s(self) -> np.ndarray:
        """Track times relative to its start (ns, as float: exact below 104 days)."""
        return (self.t_ns - self.t_ns[0]).astype(float)

    @cached_property
    def _slerp(self) -> Slerp:
        return Slerp(self._rel_s, self.R_W_B)

    def poses_at(self, t_ns: np.ndarray, clamp: bool = False) -> np.ndarray:
        """Interpolated ``T_W_B`` as (N, 4, 4); ``clamp``: times outside the track get its
        end poses instead of an error."""
        if clamp:
            t_ns = np.clip(np.asarray(t_ns, dtype=np.int64), *self.span_ns)
        R, p = self.at(t_ns)
        T = np.tile(np.eye(4), (len(p), 1, 1))
        T[:, :3, :3] = R.as_matrix()
        T[:, :3, 3] = p
        return T


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross products of (n, 3) arrays (``np.cross`` is 3x slower on these)."""
    ax, ay, az = a[:, 0], a[:, 1], a[:, 2]
    bx, by, bz = b[:, 0], b[:, 1], b[:, 2]
    return np.column_stack([ay * bz - az * by, az * bx - ax * bz, ax * by - ay * bx])


def _quat_multiply(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Hamilton products of (n, 4) x, y, z, w quaternions."""
    av, aw, bv, bw = a[:, :3], a[:, 3:], b[:, :3], b[:, 3:]
    v = aw * bv + bw * av + _cross(av, bv)
    w = aw * bw - np.einsum("ij,ij->i", av, bv)[:, None]
    return np.column_stack([v, w])


def _quat_rotate(q: np.ndarray, v: np.ndarray) -> np.ndarray:
    """(n, 3) vectors rotated by unit (n, 4) x, y, z, w quaternions."""
    u, w = q[:, :3], q[:, 3:]
    t = 2.0 * _cross(u, v)
    return v + w * t + _cross(u, t)

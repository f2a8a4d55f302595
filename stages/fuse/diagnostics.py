"""After the solve: is the laser's clock offset from the IMU's?

A constant offset between scan and image/IMU timestamps cannot be seen in the
timestamps themselves, but it shows in the scan matches: ICP measures the
motion between the instants the scans were really taken, so the optimised
IMU-rate trajectory agrees best with the matches when it is read at the
scans' times shifted by that offset.  The offset that minimises the planar
disagreement over all matches is reported; a large one is a warning that
the hybrid ranges were taken at the wrong place.  The matches the prediction
gate refused are read too: a late laser's matches are the ones that contradict
the IMU.  The estimate can be biased towards zero (the trajectory is fitted to
the mistimed matches the gate lets through: a true 150 ms offset read as
80–125 ms before the gate, 145 ms with it), so it is a detector, not a
calibration.
"""

from __future__ import annotations

import numpy as np
from hybridnav.datasets.pose_track import PoseTrack
from hybridnav.stages.fuse.scanmatch import KeyframeMatch
from scipy.spatial.transform import Rotation

SEARCH_S = 0.5
STEP_S = 0.005
MAX_MATCHES = 200


def scan_time_offset(
    matches: list[KeyframeMatch],
    keyframe_t_ns: np.ndarray,
    dense_t_ns: np.ndarray,
    dense_poses: np.ndarray,
    T_B_L: np.ndarray,
) -> float | None:
    """The laser clock offset (s) that best explains the scan matches, or None (too few)."""
    if len(matches) < 5 or dense_t_ns.size < 2:
        return None
    if len(matches) > MAX_MATCHES:  # evenly spread: bounded memory on long sessions
        matches = [matches[i] for i in np.linspace(0, len(matches) - 1, MAX_MATCHES).astype(int)]
    i = np.array([m.target for m in matches])
    j = np.array([m.source for m in matches])
    T_meas = np.stack([m.T_L for m in matches])
    deltas = np.arange(-SEARCH_S, SEARCH_S + 1e-9, STEP_S)
    shifts = np.round(deltas * 1e9).astype(np.int64)
    # Every candidate time at once: (candidates, matches) for both ends of each match.
    t_a = keyframe_t_ns[i][None, :] - shifts[:, None]
    t_b = keyframe_t_ns[j][None, :] - shifts[:, None]
    track = PoseTrack.from_arrays(
        dense_t_ns, dense_poses[:, :3, 3], Rotation.from_matrix(dense_poses[:, :3, :3])
    )

    def poses(q_ns: np.ndarray) -> np.ndarray:
        return track.poses_at(q_ns.ravel(), clamp=True).reshape(*q_ns.shape, 4, 4)

    A, B = poses(t_a), poses(t_b)
    T_L_B = np.linalg.inv(T_B_L)
    rel = T_L_B @ np.linalg.solve(A, B) @ T_B_L
    d_xy = rel[..., :2, 3] - T_meas[None, :, :2, 3]
    yaw = np.arctan2(rel[..., 1, 0], rel[..., 0, 0])
    d_yaw = np.angle(np.exp(1j * (yaw - np.arctan2(T_meas[:, 1, 0], T_meas[:, 0, 0])[None])))
    cost = np.sum(d_xy**2, axis=(1, 2)) + np.sum((10.0 * d_yaw) ** 2, axis=1)
    return float(deltas[int(np.argmin(cost))])

"""Pose interpolation: the one ``PoseTrack`` the map stage, the evaluation and the laser
clock check share, against closed-form motions."""

from __future__ import annotations

import numpy as np
import pytest
from hybridnav.datasets.geometry import R_to_quat_wxyz
from hybridnav.datasets.groundtruth import StateTrajectory
from hybridnav.datasets.pose_track import PoseTrack
from scipy.spatial.transform import Rotation

T0 = 1_700_000_000_000_000_000
"""A realistic epoch: the times must not lose their nanoseconds in float arithmetic."""


def _turn(n: int = 11) -> tuple[np.ndarray, np.ndarray, Rotation]:
    """A body turning at a constant 0.2 rad/s about z while moving along x at 2 m/s,
    sampled every 100 ms."""
    t_ns = T0 + np.arange(n, dtype=np.int64) * 100_000_000
    s = (t_ns - T0) * 1e-9
    p = np.column_stack([2.0 * s, np.zeros(n), np.full(n, 1.5)])
    return t_ns, p, Rotation.from_euler("z", 0.2 * s[:, None])


def test_between_samples_rotation_follows_the_geodesic_and_position_the_chord():
    t_ns, p, R = _turn()
    track = PoseTrack.from_arrays(t_ns, p, R)
    query = T0 + np.array([35_000_000, 512_345_678, 1_000_000_000])
    T = track.poses_at(query)
    s = (query - T0) * 1e-9
    yaw = np.arctan2(T[:, 1, 0], T[:, 0, 0])
    np.testing.assert_allclose(yaw, 0.2 * s, atol=1e-12)
    np.testing.assert_allclose(
        T[:, :3, 3], np.column_stack([2.0 * s, np.zeros(3), np.full(3, 1.5)])
    )


def test_a_time_outside_the_track_is_refused_not_extrapolated():
    t_ns, p, R = _turn()
    track = PoseTrack.from_arrays(t_ns, p, R)
    assert track.covers(np.array([t_ns[0], t_ns[-1], t_ns[-1] + 1])).tolist() == [
        True,
        True,
        False,
    ]
    with pytest.raises(ValueError, match="outside"):
        track.at(np.array([t_ns[-1] + 1]))


def test_repeated_timestamps_keep_the_first_pose():
    t_ns, p, R = _turn(4)
    t_ns = np.insert(t_ns, 2, t_ns[1])
    p = np.insert(p, 2, p[1] + 5.0, axis=0)
    R = Rotation.concatenate([R[:2], R[1:2], R[2:]])
    track = PoseTrack.from_arrays(t_ns, p, R)
    assert track.t_ns.size == 4
    np.testing.assert_allclose(track.poses_at(t_ns[1:2])[0, :3, 3], p[1])


def test_ground_truth_is_clipped_to_its_span():
    """The truth of a session is read at keyframe times that may sit a few IMU samples
    beyond its last state: those get the end pose, not an error."""
    t_ns, p, R = _turn()
    zeros = np.zeros_like(p)
    truth = StateTrajectory(t_ns, p, R_to_quat_wxyz(R.as_matrix()), zeros, zeros, zeros)
    T = truth.poses_at(np.array([t_ns[0] - 5, t_ns[5], t_ns[-1] + 50_000_000]))
    np.testing.assert_allclose(T[:, :3, 3], p[[0, 5, -1]], atol=1e-12)
    np.testing.assert_allclose(T[1, :3, :3], R[5].as_matrix(), atol=1e-12)


def test_place_is_at_applied_to_the_points():
    """``place`` (numpy quaternions) moves every point by the pose ``at`` gives at its time,
    on a tumbling track, at the ends and on the samples too."""
    rng = np.random.default_rng(5)
    n = 300
    t_ns = T0 + np.cumsum(rng.integers(4_000_000, 6_000_000, n)).astype(np.int64)
    R = Rotation.from_rotvec(np.cumsum(rng.normal(0, 0.3, (n, 3)), axis=0))
    track = PoseTrack.from_arrays(t_ns, np.cumsum(rng.normal(0, 0.1, (n, 3)), axis=0), R)
    query = np.concatenate([t_ns[[0, -1, 7]], rng.integers(t_ns[0], t_ns[-1], 5000)])
    p_B = rng.normal(0, 10, (len(query), 3))
    R_at, p_at = track.at(query)
    np.testing.assert_allclose(track.place(query, p_B), R_at.apply(p_B) + p_at, atol=1e-9)
    with pytest.raises(ValueError):
        track.place(np.array([t_ns[0] - 1]), np.zeros((1, 3)))

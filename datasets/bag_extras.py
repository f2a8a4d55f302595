"""What a bag says besides its sensor streams: static transforms, satellite fixes, truth.

* ``/tf_static`` (``tf2_msgs/TFMessage``), and the transforms of ``/tf`` that never
  change over the bag, are the rig's extrinsics when no extrinsics file is given:
  ``T_BS`` of a sensor is the chain body frame → sensor frame through them.
* ``sensor_msgs/NavSatFix`` becomes ``Dataset.gnss``: fixes with a status below
  ``STATUS_FIX`` (0) are left out and counted; latitude, longitude and altitude go
  to ENU about the first valid fix (``datasets.geodetic``); the noise is the median
  horizontal σ of the stated covariances, unknown when none is stated.
* A ``nav_msgs/Odometry`` / ``geometry_msgs/PoseStamped`` topic named in the topic
  mapping (``ground_truth:``) becomes the dataset's ground-truth states, moved from the
  message's frame to the body through the static transforms when they link the two.
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.datasets.extrinsics import Extrinsics
from hybridnav.datasets.geodetic import geodetic_to_enu
from hybridnav.datasets.geometry import (
    R_to_quat_wxyz,
    invert_T,
    make_T,
    quat_wxyz_to_R,
    quat_xyzw_to_wxyz,
)
from hybridnav.datasets.gnss import GnssFixes
from hybridnav.datasets.groundtruth import StateTrajectory

TF_TYPES = ("tf2_msgs/msg/TFMessage", "tf/msg/tfMessage")
NAVSAT_TYPES = ("sensor_msgs/msg/NavSatFix",)
STATIC_TOLERANCE = 1e-9
"""A ``/tf`` transform whose entries never move more than this is static."""

Messages = Callable[[list[str]], Iterator[tuple[str, int, Any, str, int]]]
"""``rosbag._messages`` bound to an open reader: (topic, index, msg, msgtype, t_bag)."""


@dataclass
class StaticTree:
    """Static transforms: child frame -> (parent frame, ``T_parent_child``)."""

    edges: dict[str, tuple[str, np.ndarray]] = field(default_factory=dict)

    def _to_root(self, frame: str) -> tuple[str, np.ndarray]:
        T, seen = np.eye(4), {frame}
        while frame in self.edges:
            parent, T_pc = self.edges[frame]
            if parent in seen:
                break
            seen.add(parent)
            T, frame = T_pc @ T, parent
        return frame, T

    def T(self, a: str, b: str) -> np.ndarray | None:
        """``T_a_b`` when both frames hang in one tree, else ``None``."""
        root_a, T_ra = self._to_root(a)
        root_b, T_rb = self._to_root(b)
        return invert_T(T_ra) @ T_rb if root_a == root_b else None


def _transform(ts: Any) -> tuple[str, str, np.ndarray]:
    t, q = ts.transform.translation, ts.transform.rotation
    R = quat_wxyz_to_R(quat_xyzw_to_wxyz(np.array([q.x, q.y, q.z, q.w], dtype=float)))
    return (
        str(ts.header.frame_id).lstrip("/"),
        str(ts.child_frame_id).lstrip("/"),
        make_T(R, [t.x, t.y, t.z]),
    )


def static_tree(messages: Messages, tf_static: list[str], tf: list[str]) -> StaticTree:
    """The static transforms of the ``tf_static`` topics and the unchanging ones of ``tf``."""
    tree = StaticTree()
    for _, _, msg, _, _ in messages(tf_static):
        for ts in msg.transforms:
            parent, child, T = _transform(ts)
            tree.edges[child] = (parent, T)
    first: dict[str, tuple[str, np.ndarray]] = {}
    moving: set[str] = set()
    for _, _, msg, _, _ in messages(tf):
        for ts in msg.transforms:
            parent, child, T = _transform(ts)
            known = first.setdefault(child, (parent, T))
            if known[0] != parent or np.max(np.abs(known[1] - T)) > STATIC_TOLERANCE:
                moving.add(child)
    for child, edge in first.items():
        if child not in moving and child not in tree.edges:
            tree.edges[child] = edge
    return tree


def tf_extrinsics(
    path: Path, tree: StaticTree, body: str | None, frames: dict[str, str]
) -> Extrinsics | None:
    """``Extrinsics`` of every sensor frame the static tree links to ``body``."""
    if body is None or not tree.edges:
        return None
    poses = {}
    for frame in set(frames.values()):
        T = tree.T(body, frame)
        if T is not None:
            poses[frame] = T
    return Extrinsics(path=Path(f"{path}:/tf_static"), poses=poses, used=set(poses))


@dataclass(frozen=True)
class NavSatRead:
    """The fixes of one NavSatFix topic and how many were left out."""

    fixes: GnssFixes
    origin: tuple[float, float, float]
    """Latitude, longitude (deg) and altitude (m) of W's origin (the first valid fix)."""
    no_fix: int


def read_navsat(messages: Messages, topic: str, stamp: Callable[[Any], int]) -> NavSatRead | None:
    """The fixes of ``topic`` in ENU, or ``None`` when it holds no valid fix."""
    t, geo, sigma = [], [], []
    no_fix = 0
    for _, _, msg, _, _ in messages([topic]):
        values = (msg.latitude, msg.longitude, msg.altitude)
        if msg.status.status < 0 or not np.all(np.isfinite(values)):
            no_fix += 1
            continue
        t.append(stamp(msg))
        geo.append(values)
        if int(msg.position_covariance_type) > 0:
            cov = np.asarray(msg.position_covariance, dtype=float)
            sigma.append(float(np.sqrt(0.5 * (cov[0] + cov[4]))))
    if not t:
        return None
    g = np.asarray(geo, dtype=float)
    order = np.argsort(np.asarray(t), kind="stable")
    t_ns = np.asarray(t, dtype=np.int64)[order]
    keep = np.concatenate([[True], np.diff(t_ns) > 0])
    origin = (float(g[order[0], 0]), float(g[order[0], 1]), float(g[order[0], 2]))
    p = geodetic_to_enu(g[order, 0], g[order, 1], g[order, 2], origin)
    fixes = GnssFixes(t_ns[keep], p[keep], float(np.median(sigma)) if sigma else None)
    return NavSatRead(fixes, origin, no_fix + int(np.count_nonzero(~keep)))


POSE_TYPES = (
    "nav_msgs/msg/Odometry",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/PoseWithCovarianceStamped",
)
"""Message types a bag's ground-truth topic may carry (``BagOptions.ground_truth``)."""


@dataclass(frozen=True)
class PoseTruth:
    """The poses of a ground-truth topic: ``T_W_X`` of the frame ``frame`` (``None``: the
    message does not say which; Odometry's ``child_frame_id`` otherwise)."""

    t_ns: np.ndarray
    T_W_X: np.ndarray
    frame: str | None


def read_pose_truth(
    messages: Messages, topic: str, stamp: Callable[[Any], int]
) -> PoseTruth | None:
    """The stamped poses of an Odometry / PoseStamped topic, in time order, duplicates dropped."""
    t, poses, frame = [], [], None
    for _, _, msg, msgtype, _ in messages([topic]):
        pose = msg.pose.pose if msgtype != "geometry_msgs/msg/PoseStamped" else msg.pose
        if msgtype == "nav_msgs/msg/Odometry":
            frame = str(msg.child_frame_id).lstrip("/") or None
        p, q = pose.position, pose.orientation
        R = quat_wxyz_to_R(quat_xyzw_to_wxyz(np.array([q.x, q.y, q.z, q.w], dtype=float)))
        t.append(stamp(msg))
        poses.append(make_T(R, [p.x, p.y, p.z]))
    if len(t) < 2:
        return None
    order = np.argsort(np.asarray(t), kind="stable")
    t_ns = np.asarray(t, dtype=np.int64)[order]
    keep = np.concatenate([[True], np.diff(t_ns) > 0])
    return PoseTruth(t_ns[keep], np.asarray(poses)[order][keep], frame)


def truth_states(truth: PoseTruth, T_X_B: np.ndarray) -> StateTrajectory:
    """Body states ``T_W_B = T_W_X · T_X_B``; velocity by central differences of the
    positions; the biases are unknown (NaN), since no pose topic carries them."""
    T = truth.T_W_X @ T_X_B
    p = T[:, :3, 3]
    v = np.gradient(p, (truth.t_ns - truth.t_ns[0]) * 1e-9, axis=0)  # seconds since the
    # first pose: absolute epoch seconds in float64 keep only ~0.2 µs
    nan = np.full_like(p, np.nan)
    return StateTrajectory(truth.t_ns, p, R_to_quat_wxyz(T[:, :3, :3]), v, nan, nan.copy())

"""Ground-truth types and their files (SPEC section 4, ``groundtruth/``).

The simulator always writes them; recorded datasets may have some or none.
They are optional fields of a dataset, never probed with ``hasattr``.
Ground truth is small (one row per state or view), so it is read whole
when a dataset is opened, with the same strict CSV parser as the streams.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property
from pathlib import Path

import numpy as np
from hybridnav.datasets import layout
from hybridnav.datasets.calibration_file import load_calibration_yaml
from hybridnav.datasets.csvio import read_csv_blocks
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.geometry import make_T, quat_wxyz_to_R, quat_wxyz_to_xyzw
from hybridnav.datasets.pose_track import PoseTrack
from scipy.spatial.transform import Rotation

STATE_COLUMNS = (
    "#timestamp",
    "p_RS_R_x [m]", "p_RS_R_y [m]", "p_RS_R_z [m]",
    "q_RS_w []", "q_RS_x []", "q_RS_y []", "q_RS_z []",
    "v_RS_R_x [m s^-1]", "v_RS_R_y [m s^-1]", "v_RS_R_z [m s^-1]",
    "b_w_RS_S_x [rad s^-1]", "b_w_RS_S_y [rad s^-1]", "b_w_RS_S_z [rad s^-1]",
    "b_a_RS_S_x [m s^-2]", "b_a_RS_S_y [m s^-2]", "b_a_RS_S_z [m s^-2]",
)  # fmt: skip
"""EuRoC ``state_groundtruth_estimate0/data.csv`` columns: T_W_B, v_W_B and the IMU biases."""

STAND_POSE_COLUMNS = ("#timestamp [ns]", *(f"T_C_O_{i}{j}" for i in range(4) for j in range(4)))

FEATURE_COLUMNS = (
    "#timestamp [ns]",
    "p2_L_x [m]", "p2_L_y [m]", "p3_L_x [m]", "p3_L_y [m]", "p4_L_x [m]", "p4_L_y [m]",
    "p2_O_y [m]", "p2_O_z [m]", "p3_O_y [m]", "p3_O_z [m]", "p4_O_y [m]", "p4_O_z [m]",
    "p23 [m]", "p34 [m]", "pB3 [m]",
)  # fmt: skip
"""``groundtruth/features.csv``: the true laser feature points of every calibration view, in
the laser frame (z = 0) and in the stand frame (p2, p3 at x = 0; p4 at x = d)."""


@dataclass(frozen=True)
class StateTrajectory:
    """Body states over time: the simulator's truth or a reference trajectory."""

    t_ns: np.ndarray
    """int64, shape (N,)."""
    p_W_B: np.ndarray
    """(N, 3) positions of the body in the world, m."""
    q_W_B: np.ndarray
    """(N, 4) orientations, ``w x y z``."""
    v_W_B: np.ndarray
    """(N, 3) velocities in the world frame, m/s."""
    b_g: np.ndarray
    """(N, 3) gyroscope bias, rad/s."""
    b_a: np.ndarray
    """(N, 3) accelerometer bias, m/s²."""

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def until(self, t_ns: int) -> StateTrajectory:
        """The states up to ``t_ns`` (inclusive): a prefix of a session needs only its part."""
        n = int(np.searchsorted(self.t_ns, t_ns, side="right"))
        part = (self.p_W_B, self.q_W_B, self.v_W_B, self.b_g, self.b_a)
        return StateTrajectory(self.t_ns[:n], *(a[:n] for a in part))

    @cached_property
    def track(self) -> PoseTrack:
        """The poses as an interpolating track (built once: the evaluation and the map
        stage query it repeatedly)."""
        R = Rotation.from_quat(quat_wxyz_to_xyzw(self.q_W_B))
        return PoseTrack.from_arrays(self.t_ns, self.p_W_B, R)

    def poses_at(self, t_ns: np.ndarray) -> np.ndarray:
        """``T_W_B`` at times ``t_ns`` (clipped to the span), shape (N, 4, 4): slerp on the
        rotation, linear on the position, as evo's interpolation sync does."""
        return self.track.poses_at(t_ns, clamp=True)

    def poses(self, rows: slice = slice(None)) -> np.ndarray:
        """``T_W_B`` of the states ``rows`` (all by default), shape (N, 4, 4); a slice lets a
        long truth be converted chunk by chunk."""
        q, p = self.q_W_B[rows], self.p_W_B[rows]
        T = np.tile(np.eye(4), (len(p), 1, 1))
        T[:, :3, :3] = quat_wxyz_to_R(q)
        T[:, :3, 3] = p
        return T


@dataclass(frozen=True)
class StandPoses:
    """``T_C_O`` of the stand in every calibration view, keyed by the view's image time."""

    t_ns: np.ndarray
    T_C_O: np.ndarray
    """(N, 4, 4)."""


@dataclass(frozen=True)
class FeaturePoints:
    """True laser feature points of every calibration view (the columns of ``FEATURE_COLUMNS``)."""

    t_ns: np.ndarray
    p_L: np.ndarray
    """(N, 3, 2): p2, p3, p4 in the laser plane (x, y)."""
    p_O: np.ndarray
    """(N, 3, 2): p2, p3, p4 in the stand frame (y, z)."""
    p23: np.ndarray
    p34: np.ndarray
    pB3: np.ndarray


@dataclass(frozen=True)
class GroundTruth:
    """Everything a dataset knows to be true; each part is ``None`` when absent."""

    states: StateTrajectory | None = None
    T_C_L: np.ndarray | None = None
    """True laser→camera extrinsic from ``groundtruth/calibration.yaml``."""
    intrinsics: tuple[float, float, float, float] | None = None
    """True ``fx, fy, cx, cy`` when the dataset's camera config was perturbed."""
    stand_poses: StandPoses | None = None
    features: FeaturePoints | None = None
    world_ply: Path | None = None


def state_rows(states: StateTrajectory) -> np.ndarray:
    """The numeric body of ``state.csv`` (without the int timestamp), shape (N, 16)."""
    return np.column_stack([states.p_W_B, states.q_W_B, states.v_W_B, states.b_g, states.b_a])


def states_from_rows(t_ns: np.ndarray, rows: np.ndarray) -> StateTrajectory:
    """Inverse of ``state_rows``: a trajectory from a timestamp column and 16 numbers a row."""
    return StateTrajectory(
        t_ns=np.asarray(t_ns, dtype=np.int64),
        p_W_B=rows[:, 0:3],
        q_W_B=rows[:, 3:7],
        v_W_B=rows[:, 7:10],
        b_g=rows[:, 10:13],
        b_a=rows[:, 13:16],
    )


def pose_at(states: StateTrajectory, i: int) -> np.ndarray:
    """``T_W_B`` of state ``i``."""
    return make_T(quat_wxyz_to_R(states.q_W_B[i]), states.p_W_B[i])


def _read_all(path: Path, n_columns: int) -> tuple[np.ndarray, np.ndarray]:
    t, v = [], []
    for block in read_csv_blocks(path, n_columns):
        t.append(block.t_ns)
        v.append(np.asarray(block.values))
    if not t:
        return np.zeros(0, dtype=np.int64), np.zeros((0, n_columns - 1))
    return np.concatenate(t), np.concatenate(v)


def _read_calibration(
    path: Path,
) -> tuple[np.ndarray, tuple[float, float, float, float] | None]:
    data, calibration = load_calibration_yaml(path)
    T_C_L = calibration.T_C_L
    intrinsics = None
    if "intrinsics" in data:
        values = data["intrinsics"]
        try:
            numbers = [float(v) for v in values]
        except (TypeError, ValueError) as exc:
            raise DatasetError(path, "must be a list of 4 numbers", "key 'intrinsics'") from exc
        if len(numbers) != 4 or not np.all(np.isfinite(numbers)):
            raise DatasetError(path, "must be 4 finite numbers fx fy cx cy", "key 'intrinsics'")
        intrinsics = (numbers[0], numbers[1], numbers[2], numbers[3])
    return T_C_L, intrinsics


def read_stand_poses(path: Path) -> StandPoses:
    """A stand-pose file (``groundtruth/stand_poses.csv``, or the calibrate stage's
    ``calibration_stand_poses.csv``: the same columns)."""
    t, rows = _read_all(path, len(STAND_POSE_COLUMNS))
    return StandPoses(t, rows.reshape(-1, 4, 4))


def read_ground_truth(root: Path) -> GroundTruth | None:
    """Read whatever ``root/groundtruth/`` holds; ``None`` when the folder is absent.

    Raises:
        DatasetError: a ground-truth file that is present but malformed.
    """
    gt_dir = root / layout.GROUNDTRUTH_DIR
    if not gt_dir.is_dir():
        return None
    states: StateTrajectory | None = None
    state_path = gt_dir / layout.STATE_CSV
    if state_path.is_file():
        t, rows = _read_all(state_path, len(STATE_COLUMNS))
        states = states_from_rows(t, rows)
    T_C_L, intrinsics = None, None
    calib_path = gt_dir / layout.CALIBRATION_YAML
    if calib_path.is_file():
        T_C_L, intrinsics = _read_calibration(calib_path)
    stand_poses = None
    poses_path = gt_dir / layout.STAND_POSES_CSV
    if poses_path.is_file():
        stand_poses = read_stand_poses(poses_path)
    features = None
    features_path = gt_dir / layout.FEATURES_CSV
    if features_path.is_file():
        t, rows = _read_all(features_path, len(FEATURE_COLUMNS))
        n = t.shape[0]
        features = FeaturePoints(
            t_ns=t,
            p_L=rows[:, 0:6].reshape(n, 3, 2),
            p_O=rows[:, 6:12].reshape(n, 3, 2),
            p23=rows[:, 12],
            p34=rows[:, 13],
            pB3=rows[:, 14],
        )
    world = gt_dir / layout.WORLD_PLY
    return GroundTruth(
        states=states,
        T_C_L=T_C_L,
        intrinsics=intrinsics,
        stand_poses=stand_poses,
        features=features,
        world_ply=world if world.is_file() else None,
    )


def ground_truth_parts(gt: GroundTruth | None) -> list[str]:
    """Names of the parts a ground truth holds, for reports (``states``, ``T_C_L``, ...)."""
    if gt is None:
        return []
    parts = {
        "states": gt.states,
        "T_C_L": gt.T_C_L,
        "intrinsics": gt.intrinsics,
        "stand_poses": gt.stand_poses,
        "features": gt.features,
        "world_ply": gt.world_ply,
    }
    return [name for name, value in parts.items() if value is not None]

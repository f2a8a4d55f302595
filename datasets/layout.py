"""The native dataset layout of SPEC section 4: file names, CSV headers, ``dataset.yaml``.

Definitions only, shared by the reader, the writer and the simulator, so that
the three cannot disagree about a header or a folder name.
"""

from __future__ import annotations

from typing import Any, Literal

from hybridnav.datasets.limits import name_problem
from hybridnav.datasets.stands import Stand
from pydantic import BaseModel, ConfigDict, Field, field_validator

DATASET_YAML = "dataset.yaml"
SENSOR_YAML = "sensor.yaml"
DATA_CSV = "data.csv"
RANGES_NPY = "ranges.npy"
INTENSITIES_NPY = "intensities.npy"
IMAGE_DIR = "data"
GROUNDTRUTH_DIR = "groundtruth"
STATE_CSV = "state.csv"
CALIBRATION_YAML = "calibration.yaml"
STAND_POSES_CSV = "stand_poses.csv"
FEATURES_CSV = "features.csv"
WORLD_PLY = "world.ply"

CAMERA_HEADER = ("#timestamp [ns]", "filename")
LASER_HEADER = ("#timestamp [ns]", "row")
IMU_HEADER = (
    "#timestamp [ns]",
    "w_RS_S_x [rad s^-1]", "w_RS_S_y [rad s^-1]", "w_RS_S_z [rad s^-1]",
    "a_RS_S_x [m s^-2]", "a_RS_S_y [m s^-2]", "a_RS_S_z [m s^-2]",
)  # fmt: skip

SENSOR_PREFIXES = {"cam": "camera", "scan": "laser", "imu": "imu"}
"""Sensor folders are named ``cam<N>``, ``scan<N>``, ``imu<N>``; the prefix gives the kind."""

DEFAULT_GRAVITY = 9.80665


class DatasetInfo(BaseModel):
    """``dataset.yaml``: what the dataset is and, for calibration sessions, its stand."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    name: str = Field(min_length=1)
    kind: Literal["calibration", "navigation"]
    gravity: float = Field(DEFAULT_GRAVITY, gt=0.0, allow_inf_nan=False)
    """Magnitude of gravity (m/s²); the world frame's gravity vector is (0, 0, −g)."""
    stand: Stand | None = None
    """The calibration stand (required for calibration sessions)."""
    notes: Any = None
    """Free-form notes, kept as written."""

    @field_validator("name")
    @classmethod
    def _safe_name(cls, v: str) -> str:
        """The name becomes ``OUT/<name>/`` and is printed: printable, short, one folder
        name (``datasets.limits.name_problem``, docs/safety.md)."""
        problem = name_problem(v)
        if problem is not None:
            raise ValueError(f"the dataset name {problem}")
        return v


def sensor_kind(folder_name: str) -> str | None:
    """``camera``, ``laser`` or ``imu`` for a sensor folder name, ``None`` for anything else."""
    for prefix, kind in SENSOR_PREFIXES.items():
        rest = folder_name[len(prefix) :]
        if folder_name.startswith(prefix) and rest.isdigit():
            return kind
    return None

"""Writing the fuse stage's files: TUM trajectories, the covariance CSV, the metrics JSON.

TUM (``t x y z qx qy qz qw``, time in seconds, ``T_W_B``) is what evo and the
TUM RGB-D tools read; quaternions are converted in ``datasets.geometry`` only.
Times are written with nanosecond digits so that the int-ns timestamps of the
dataset survive the round trip.  ``trajectory_fused_cov.csv`` holds, per
keyframe, the 6×6 marginal covariance of ``T_W_B`` in GTSAM's Pose3 tangent
(rotation then translation, body frame), row major, as docs/interfaces.md states.
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.datasets.atomic import atomic_open, write_text
from hybridnav.datasets.geometry import R_to_quat_wxyz, quat_wxyz_to_xyzw

TUM_ROW = "%.6f %.6f %.6f %.9f %.9f %.9f %.9f"
COV_HEADER = "#timestamp [ns]," + ",".join(f"c{i}{j}" for i in range(6) for j in range(6))


class TumWriter:
    """A TUM file written chunk by chunk (atomically: complete under its name or absent)."""

    def __init__(self, path: Path) -> None:
        self._context = atomic_open(path)
        self._fh = self._context.__enter__()
        self._fh.write("# timestamp tx ty tz qx qy qz qw\n")

    def write(self, t_ns: np.ndarray, poses: np.ndarray) -> None:
        """Append poses (n, 4, 4) at int-ns times (n,)."""
        if len(poses) == 0:
            return
        q = quat_wxyz_to_xyzw(R_to_quat_wxyz(poses[:, :3, :3]))
        t = np.asarray(t_ns, dtype=np.int64)
        stamps = np.char.add(
            np.char.add((t // 1_000_000_000).astype(str), "."),
            np.char.zfill((t % 1_000_000_000).astype(str), 9),
        )
        body = np.column_stack([poses[:, :3, 3], q])
        self._fh.write(
            "".join(
                f"{stamp} {TUM_ROW % tuple(row)}\n" for stamp, row in zip(stamps, body, strict=True)
            )
        )

    def __enter__(self) -> TumWriter:
        return self

    def __exit__(self, *exc: object) -> None:
        self._context.__exit__(*exc)


def write_tum(path: Path, t_ns: np.ndarray, poses: np.ndarray) -> None:
    """One line per pose: seconds (9 decimals), position, quaternion x y z w."""
    with TumWriter(path) as writer:
        writer.write(t_ns, poses)


def write_covariances(path: Path, t_ns: np.ndarray, covariances: np.ndarray) -> None:
    """``#timestamp [ns]`` then the 36 numbers of each 6×6 covariance, row major."""
    with atomic_open(path) as fh:
        fh.write(COV_HEADER + "\n")
        for t, P in zip(t_ns, covariances, strict=True):
            fh.write(f"{int(t)}," + ",".join(f"{x:.9e}" for x in P.ravel()) + "\n")


def _clean(value: Any) -> Any:
    """Plain JSON: numpy types to Python, NaN and inf to null."""
    if isinstance(value, dict):
        return {str(k): _clean(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_clean(v) for v in value]
    if isinstance(value, np.ndarray):
        return _clean(value.tolist())
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def write_json(path: Path, data: dict) -> None:
    """Metrics as indented JSON with sorted keys (byte-identical for the same figures)."""
    write_text(path, json.dumps(_clean(data), indent=2, sort_keys=True) + "\n")

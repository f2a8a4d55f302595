"""A TUM trajectory also written as KITTI poses and as an EuRoC ground-truth CSV.

The fuse stage writes TUM (``t x y z qx qy qz qw``); other tools want the other two
formats evo reads: KITTI (12 numbers per line, the row-major 3×4 ``[R|t]``, no stamps)
and EuRoC's ``state_groundtruth_estimate0/data.csv`` columns (``#timestamp [ns]``,
``p_RS_R_x [m]`` ... ``q_RS_w []`` ... ``q_RS_z []``).  Numbers are written with 17
significant digits (``repr``), so a file read back (evo's readers) gives the TUM poses
to the last bit of the quaternion → matrix conversion.
"""

from __future__ import annotations

from enum import StrEnum
from pathlib import Path

import numpy as np
from hybridnav.datasets.atomic import write_text
from hybridnav.datasets.errors import InputError
from hybridnav.datasets.geometry import quat_wxyz_to_R, quat_xyzw_to_wxyz

EUROC_HEADER = "#timestamp [ns]," + ",".join(
    [f"p_RS_R_{a} [m]" for a in "xyz"] + [f"q_RS_{a} []" for a in "wxyz"]
)


class OutputFormat(StrEnum):
    """Values of ``--trajectory-format``."""

    tum = "tum"
    kitti = "kitti"
    euroc = "euroc"


SUFFIX = {OutputFormat.kitti: ".kitti.txt", OutputFormat.euroc: ".euroc.csv"}
"""Replaces ``.tum`` in the converted file's name."""


def _read_tum(path: Path) -> np.ndarray:
    try:
        table = np.loadtxt(path, comments="#", ndmin=2)
    except ValueError as exc:
        raise InputError(path, f"not a TUM trajectory ({exc})") from exc
    if table.shape[1] != 8:
        raise InputError(path, f"{table.shape[1]} columns, a TUM trajectory has 8")
    return table


def kitti_text(table: np.ndarray) -> str:
    """KITTI lines of TUM rows."""
    R = quat_wxyz_to_R(quat_xyzw_to_wxyz(table[:, 4:8]))
    rows = np.concatenate([R, table[:, 1:4, None]], axis=2).reshape(-1, 12)
    return "".join(" ".join(repr(float(v)) for v in row) + "\n" for row in rows)


def euroc_text(table: np.ndarray) -> str:
    """EuRoC CSV of TUM rows (stamps in integer nanoseconds)."""
    t_ns = np.round(table[:, 0] * 1e9).astype(np.int64)
    q = quat_xyzw_to_wxyz(table[:, 4:8])
    lines = [EUROC_HEADER]
    for t, p, qq in zip(t_ns, table[:, 1:4], q, strict=True):
        lines.append(f"{int(t)}," + ",".join(repr(float(v)) for v in (*p, *qq)))
    return "\n".join(lines) + "\n"


def convert_trajectories(folder: Path, fmt: OutputFormat) -> list[Path]:
    """Write every ``trajectory_*.tum`` of ``folder`` also in ``fmt``; return the new files."""
    if fmt is OutputFormat.tum:
        return []
    written = []
    for tum in sorted(folder.glob("trajectory_*.tum")):
        table = _read_tum(tum)
        target = tum.with_name(tum.name.removesuffix(".tum") + SUFFIX[fmt])
        write_text(target, kitti_text(table) if fmt is OutputFormat.kitti else euroc_text(table))
        written.append(target)
    return written

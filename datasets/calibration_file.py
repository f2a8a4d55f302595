"""Reading a ``calibration.yaml`` (SPEC section 6): ``T_CL`` and the sensor pair it belongs to.

One reader for every consumer — the fuse stage's ``--calibration``, the map and the
rerun recording that must place the laser exactly as the fuse stage did, and the
simulator's ``groundtruth/calibration.yaml`` — so that a file one of them accepts
is never refused (or read differently) by another.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.geometry import is_rigid
from hybridnav.datasets.yamlio import load_yaml, matrix_from_yaml


@dataclass(frozen=True)
class Calibration:
    """What placing a laser needs from a ``calibration.yaml``: ``T_CL`` and the sensor pair."""

    T_C_L: np.ndarray
    camera: str = "cam0"
    laser: str = "scan0"
    """SPEC section 6 names no sensors; the calibrate stage writes ``camera``/``laser`` keys,
    and a file without them means cam0 and scan0 (a calibration session's pair)."""


def load_calibration_yaml(path: Path) -> tuple[dict[str, Any], Calibration]:
    """The file's mapping (for keys a caller reads besides ``T_CL``) and its ``Calibration``.

    Raises:
        DatasetError: not a mapping, no ``T_CL``, not a 4×4 matrix, or not rigid.
    """
    data = load_yaml(path)
    if not isinstance(data, dict) or "T_CL" not in data:
        raise DatasetError(path, "required key is missing", "key 'T_CL'")
    try:
        T = matrix_from_yaml(data["T_CL"], (4, 4))
    except ValueError as exc:
        raise DatasetError(path, str(exc), "key 'T_CL'") from exc
    if not is_rigid(T, tol=1e-4):
        raise DatasetError(path, "T_CL is not a rigid transform", "key 'T_CL'")
    return data, Calibration(T, str(data.get("camera", "cam0")), str(data.get("laser", "scan0")))


def read_calibration(path: Path) -> Calibration:
    """``T_CL`` (and the sensor names, when written) of a ``calibration.yaml``."""
    return load_calibration_yaml(path)[1]

"""Kalibr ``camchain.yaml``: camera intrinsics (and camera-IMU extrinsics) for bags.

Kalibr users already hold their intrinsics in this file; SPEC section 4 lets
the bag reader take them from it instead of ``CameraInfo``.  Per camera
(``cam0``, ``cam1``, ...): ``camera_model``, ``intrinsics: [fu, fv, pu, pv]``,
``distortion_model``, ``distortion_coeffs``, ``resolution: [w, h]``,
``rostopic`` and, when calibrated with an IMU, ``T_cam_imu`` (``T_C_B``, so
``T_BS`` is its inverse).  ``T_cam_laser`` (``T_CL``, as hybridnav's Kalibr-style
export writes it) is read too.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.datasets.errors import ConfigError, InputError
from hybridnav.datasets.geometry import invert_T, is_rigid
from hybridnav.datasets.yamlio import load_yaml, matrix_from_yaml

REQUIRED = ("intrinsics", "resolution")


@dataclass(frozen=True)
class CamchainCamera:
    """One camera of a camchain, in the names of ``CameraConfig``."""

    fields: dict[str, Any]
    """``camera_model``, ``resolution``, ``intrinsics``, ``distortion_model``,
    ``distortion_coefficients`` as ``CameraConfig`` takes them."""
    rostopic: str | None
    T_B_C: np.ndarray | None
    """Inverse of Kalibr's ``T_cam_imu``; ``None`` when the file has none."""
    T_C_L: np.ndarray | None = None
    """``T_cam_laser`` (laser points into the camera frame); ``None`` when absent."""


def _camera(name: str, entry: Any, path: Path) -> CamchainCamera:
    if not isinstance(entry, dict):
        raise ConfigError(path, "expected a mapping", f"key '{name}'")
    for key in REQUIRED:
        if key not in entry:
            raise ConfigError(path, "required key is missing", f"key '{name}.{key}'")
    fields = {
        "camera_model": entry.get("camera_model", "pinhole"),
        "resolution": entry["resolution"],
        "intrinsics": entry["intrinsics"],
        "distortion_model": entry.get("distortion_model", "none"),
        "distortion_coefficients": entry.get("distortion_coeffs", []),
    }
    T_C_B = _transform(entry, name, "T_cam_imu", path)
    topic = entry.get("rostopic")
    return CamchainCamera(
        fields,
        str(topic) if topic else None,
        None if T_C_B is None else invert_T(T_C_B),
        _transform(entry, name, "T_cam_laser", path),
    )


def _transform(entry: dict[str, Any], name: str, key: str, path: Path) -> np.ndarray | None:
    """The rigid 4×4 ``entry[key]``, or ``None`` when the entry has no such key."""
    if key not in entry:
        return None
    try:
        T = matrix_from_yaml(entry[key], (4, 4))
    except ValueError as exc:
        raise ConfigError(path, str(exc), f"key '{name}.{key}'") from exc
    if not is_rigid(T, tol=1e-4):
        raise ConfigError(path, "not a rigid transform", f"key '{name}.{key}'")
    return T


def load_camchain(path: Path | str) -> dict[str, CamchainCamera]:
    """Read every ``camN`` entry of a Kalibr camchain file.

    Raises:
        ConfigError: an unreadable file or a camera entry lacking intrinsics or resolution.
    """
    path = Path(path)
    try:
        data = load_yaml(path)
    except InputError as exc:
        raise ConfigError(exc.path, exc.problem, exc.record) from exc
    if not isinstance(data, dict) or not data:
        raise ConfigError(path, "expected cam0, cam1, ... entries (a Kalibr camchain.yaml)")
    return {str(name): _camera(str(name), entry, path) for name, entry in data.items()}

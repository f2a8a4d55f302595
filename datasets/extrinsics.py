"""Sensor extrinsics for bags: a small YAML file or a URDF, behind one lookup.

A bag carries no ``sensor.yaml``, so ``T_BS`` (sensor -> body, SPEC section 2)
comes from a file the user gives.  Two forms:

* YAML: ``<key>: {T_BS: <4x4 opencv-matrix or nested list>}`` (or the matrix
  directly), where ``<key>`` is a sensor name (``scan0``) or a message frame
  id (``horizontal_laser_link``), so that one file serves every bag of a rig;
* URDF (``.urdf``): the fixed-joint tree; ``T_BS = T_body_frame`` between the
  body link and the sensor's frame.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.datasets.errors import ConfigError, InputError
from hybridnav.datasets.geometry import is_rigid
from hybridnav.datasets.urdf import UrdfTree, load_urdf
from hybridnav.datasets.yamlio import load_yaml, matrix_from_yaml


@dataclass
class Extrinsics:
    """``T_BS`` lookup for the sensors of a bag.

    Attributes:
        path: the file it was read from.
        poses: YAML form: key (sensor name or frame id) -> ``T_BS``.
        urdf: URDF form: the kinematic tree.
        used: keys of ``poses`` that some sensor matched (the rest are reported).
    """

    path: Path
    poses: dict[str, np.ndarray] = field(default_factory=dict)
    urdf: UrdfTree | None = None
    used: set[str] = field(default_factory=set)

    def T_B_S(self, sensor: str, frame: str | None, body_frame: str | None) -> np.ndarray | None:
        """The pose of ``sensor`` (whose messages carry ``frame``) on the body, if known.

        Raises:
            ConfigError: a URDF that lacks the frame or reaches it through a moving joint.
        """
        if self.urdf is not None:
            if not frame:
                raise ConfigError(
                    self.path,
                    f"{sensor} has no frame id to look up in the URDF (give frames: in the "
                    "topic mapping)",
                )
            return self.urdf.T(body_frame or self.urdf.root, frame)
        for key in (sensor, frame):
            if key and key in self.poses:
                self.used.add(key)
                return self.poses[key]
        return None

    def unused(self) -> list[str]:
        """YAML keys no sensor matched (probably typos)."""
        return sorted(set(self.poses) - self.used)


def _pose(value: Any, path: Path, key: str) -> np.ndarray:
    if isinstance(value, dict) and "T_BS" in value:
        value = value["T_BS"]
    try:
        T = matrix_from_yaml(value, (4, 4))
    except ValueError as exc:
        raise ConfigError(path, str(exc), f"key '{key}'") from exc
    if not is_rigid(T, tol=1e-4):
        raise ConfigError(path, "not a rigid transform", f"key '{key}'")
    return T


def load_extrinsics(path: Path | str) -> Extrinsics:
    """Read an extrinsics YAML or URDF (told apart by the ``.urdf`` suffix).

    Raises:
        ConfigError: naming the file and key (or URDF joint) at fault.
    """
    path = Path(path)
    if path.suffix.lower() == ".urdf":
        return Extrinsics(path=path, urdf=load_urdf(path))
    try:
        data = load_yaml(path)
    except InputError as exc:
        raise ConfigError(exc.path, exc.problem, exc.record) from exc
    if not isinstance(data, dict):
        raise ConfigError(path, "expected a mapping of sensor name or frame id to T_BS")
    poses = {str(k): _pose(v, path, str(k)) for k, v in data.items()}
    return Extrinsics(path=path, poses=poses)

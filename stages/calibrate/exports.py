"""The calibration answer in the formats other robotics tools read, beside ``calibration.yaml``.

``calibration.yaml`` is hybridnav's own format; a robot needs the same ``T_CL``
where its software looks for it.  For the chosen estimate the calibrate stage
writes:

* ``calibration.kalibr.yaml``: a Kalibr camchain entry ``cam0`` (camera model,
  intrinsics, distortion, resolution) with ``T_cam_laser`` as a nested 4×4 list
  (``datasets.camchain`` reads it back);
* ``calibration.urdf``: a fixed ``<joint>`` from the camera link to the laser
  link inside a minimal ``<robot>``, so that the file itself parses as a URDF
  (``datasets.urdf`` reads it back); copy the joint into the robot's URDF;
* ``calibration.tf2.txt``: the ROS 2 and ROS 1 ``static_transform_publisher``
  command lines (parent frame = camera, child frame = laser);
* ``calibration.json``: ``T_CL``, its covariance and σ, quaternion and roll/pitch/yaw,
  views and residuals for scripts.

Frame and link names are the dataset's sensor names.  Every number is written with
``repr`` (shortest exact float text), so a file read back gives the estimate to the
last bit of its rotation → angles → rotation round trip (~1e-15).
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.datasets.atomic import write_text
from hybridnav.datasets.geometry import R_to_quat_wxyz, quat_wxyz_to_xyzw
from hybridnav.datasets.pose_readout import pose_readout, rpy_rad
from hybridnav.datasets.sensors import CameraConfig
from hybridnav.datasets.yamlio import dump_yaml, to_plain

EXPORTS = (
    "calibration.kalibr.yaml",
    "calibration.urdf",
    "calibration.tf2.txt",
    "calibration.json",
)
"""The files ``write_exports`` writes (listed in the stage's outputs)."""


def _num(x: float) -> str:
    return repr(float(x))


def kalibr_document(T_C_L: np.ndarray, camera: CameraConfig) -> dict[str, Any]:
    """A camchain mapping with one camera ``cam0`` and its ``T_cam_laser``."""
    return {
        "cam0": {
            "camera_model": camera.camera_model,
            "intrinsics": [float(v) for v in camera.intrinsics],
            "distortion_model": camera.distortion_model,
            "distortion_coeffs": [float(v) for v in camera.distortion_coefficients],
            "resolution": [int(v) for v in camera.resolution],
            "T_cam_laser": [[float(v) for v in row] for row in np.asarray(T_C_L)],
        }
    }


def urdf_text(T_C_L: np.ndarray, camera: str, laser: str) -> str:
    """A ``<robot>`` holding the two sensor links and the fixed joint camera → laser."""
    xyz = " ".join(_num(v) for v in T_C_L[:3, 3])
    rpy = " ".join(_num(v) for v in rpy_rad(T_C_L[:3, :3]))
    return (
        '<?xml version="1.0"?>\n'
        "<!-- hybridnav calibration: T_CL, the laser's pose in the camera frame. "
        "Copy the joint into your robot's URDF. -->\n"
        '<robot name="hybridnav_calibration">\n'
        f'  <link name="{camera}"/>\n'
        f'  <link name="{laser}"/>\n'
        f'  <joint name="{camera}_to_{laser}" type="fixed">\n'
        f'    <parent link="{camera}"/>\n'
        f'    <child link="{laser}"/>\n'
        f'    <origin xyz="{xyz}" rpy="{rpy}"/>\n'
        "  </joint>\n"
        "</robot>\n"
    )


def tf2_text(T_C_L: np.ndarray, camera: str, laser: str) -> str:
    """The static_transform_publisher lines of ROS 2 (named arguments) and ROS 1."""
    x, y, z = (_num(v) for v in T_C_L[:3, 3])
    roll, pitch, yaw = (_num(v) for v in rpy_rad(T_C_L[:3, :3]))
    q = quat_wxyz_to_xyzw(R_to_quat_wxyz(T_C_L[:3, :3]))
    quat = " ".join(_num(v) for v in q)
    return (
        "# T_CL from hybridnav: the laser frame's pose in the camera frame "
        "(parent = camera, child = laser)\n"
        "# ROS 2\n"
        f"ros2 run tf2_ros static_transform_publisher --x {x} --y {y} --z {z} "
        f"--roll {roll} --pitch {pitch} --yaw {yaw} --frame-id {camera} --child-frame-id {laser}\n"
        "# ROS 1 (x y z qx qy qz qw parent child)\n"
        f"rosrun tf2_ros static_transform_publisher {x} {y} {z} {quat} {camera} {laser}\n"
    )


def json_document(document: dict[str, Any], T_C_L: np.ndarray, cov: np.ndarray) -> dict[str, Any]:
    """``calibration.json``: the estimate for scripts, in SI units with a readout."""
    r = pose_readout(T_C_L, cov)
    return {
        "T_CL": np.asarray(T_C_L).tolist(),
        "frames": {"parent": document["camera"], "child": document["laser"]},
        "translation_m": T_C_L[:3, 3].tolist(),
        "quaternion_xyzw": quat_wxyz_to_xyzw(R_to_quat_wxyz(T_C_L[:3, :3])).tolist(),
        "rpy_rad": rpy_rad(T_C_L[:3, :3]).tolist(),
        "readout": {
            "translation_mm": list(r.translation_mm),
            "sigma_translation_mm": list(r.sigma_translation_mm or ()),
            "rpy_deg": list(r.rpy_deg),
            "sigma_rpy_deg": list(r.sigma_rpy_deg or ()),
        },
        "covariance": np.asarray(cov).tolist(),
        "covariance_convention": "GTSAM Pose3 tangent [rotation rad, translation m], "
        "right perturbation T·Exp(ξ)",
        "method": document["method"],
        "views": document["views"],
        "residuals": document["residuals"],
        "warnings": document["warnings"],
    }


def write_exports(
    folder: Path, document: dict[str, Any], T_C_L: np.ndarray, cov: np.ndarray, camera: CameraConfig
) -> list[str]:
    """Write ``EXPORTS`` of one estimate (its ``calibration.yaml`` mapping) into ``folder``."""
    T = np.asarray(T_C_L, dtype=float)
    cam, laser = str(document["camera"]), str(document["laser"])
    dump_yaml(folder / EXPORTS[0], kalibr_document(T, camera))
    write_text(folder / EXPORTS[1], urdf_text(T, cam, laser))
    write_text(folder / EXPORTS[2], tf2_text(T, cam, laser))
    text = json.dumps(to_plain(json_document(document, T, cov)), indent=2, ensure_ascii=False)
    write_text(folder / EXPORTS[3], text + "\n")
    return list(EXPORTS)

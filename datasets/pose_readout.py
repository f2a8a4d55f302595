"""A rigid transform as a person reads it: translation in mm, roll/pitch/yaw in degrees, σ.

The calibration answer ``T_CL`` is shown in the console, the report and every
export in this one reading, so the numbers a user compares agree to the digit.
Roll/pitch/yaw are URDF's and tf2's fixed-axis angles,
``R = Rz(yaw) · Ry(pitch) · Rx(roll)`` (scipy's extrinsic ``"xyz"``), the same
convention ``datasets.urdf`` reads back.

The covariance of a calibration is GTSAM's: 6×6 in the tangent of ``T`` with the
right perturbation ``T · Exp([ω, v])`` (rotation first).  The σ of the readout
are propagated through the first-order Jacobian of ``(t, rpy)`` with respect to
``(ω, v)``, computed by central differences on that perturbation, so a rotation
uncertainty about the laser's x axis shows up in whichever of roll/pitch/yaw it
moves.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial.transform import Rotation

_STEP = 1e-6
"""Central-difference step of the Jacobian (rad, m); its truncation error is ~1e-12."""


@dataclass(frozen=True)
class PoseReadout:
    """``T`` as translation (mm) and roll/pitch/yaw (deg), with one-sigma values if known."""

    translation_mm: tuple[float, float, float]
    rpy_deg: tuple[float, float, float]
    sigma_translation_mm: tuple[float, float, float] | None
    sigma_rpy_deg: tuple[float, float, float] | None


def rpy_rad(R: np.ndarray) -> np.ndarray:
    """Fixed-axis roll, pitch, yaw (radians) of ``R = Rz(yaw) Ry(pitch) Rx(roll)``."""
    return Rotation.from_matrix(np.asarray(R, dtype=float)).as_euler("xyz")


def _reading(T: np.ndarray) -> np.ndarray:
    return np.concatenate([1000.0 * T[:3, 3], np.degrees(rpy_rad(T[:3, :3]))])


def _perturbed(T: np.ndarray, xi: np.ndarray) -> np.ndarray:
    """``T · Exp(ξ)`` to first order in the translation (GTSAM's Pose3 retract at 0)."""
    out = np.array(T, dtype=float)
    out[:3, :3] = T[:3, :3] @ Rotation.from_rotvec(xi[:3]).as_matrix()
    out[:3, 3] = T[:3, 3] + T[:3, :3] @ xi[3:]
    return out


def readout_jacobian(T: np.ndarray) -> np.ndarray:
    """6×6 Jacobian of ``(t mm, rpy deg)`` with respect to the tangent ``(ω rad, v m)``."""
    J = np.zeros((6, 6))
    for k in range(6):
        step = np.zeros(6)
        step[k] = _STEP
        diff = _reading(_perturbed(T, step)) - _reading(_perturbed(T, -step))
        diff[3:] = (diff[3:] + 180.0) % 360.0 - 180.0  # an angle crossing ±180°
        J[:, k] = diff / (2 * _STEP)
    return J


def pose_readout(T: np.ndarray, covariance: np.ndarray | None = None) -> PoseReadout:
    """The reading of ``T`` and, given its tangent covariance, the σ of each number."""
    T = np.asarray(T, dtype=float)
    value = _reading(T)
    sigma_t = sigma_r = None
    if covariance is not None:
        J = readout_jacobian(T)
        var = np.clip(np.diag(J @ np.asarray(covariance, dtype=float) @ J.T), 0.0, None)
        s = np.sqrt(var)
        sigma_t = (float(s[0]), float(s[1]), float(s[2]))
        sigma_r = (float(s[3]), float(s[4]), float(s[5]))
    return PoseReadout(
        translation_mm=(float(value[0]), float(value[1]), float(value[2])),
        rpy_deg=(float(value[3]), float(value[4]), float(value[5])),
        sigma_translation_mm=sigma_t,
        sigma_rpy_deg=sigma_r,
    )

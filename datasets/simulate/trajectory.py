"""Smooth vehicle trajectories with exact derivatives: the kinematic truth of a session.

The IMU of a navigation session is computed from these derivatives, never from
finite differences of positions, so that a perfect strapdown integration of
the noise-free IMU reproduces the ground truth.  A vehicle trajectory is the
composition of three smooth parts:

* a planar path ``c(s)`` (a quintic B-spline in arc length ``s``, so ``c'``,
  ``c''``, ``c'''`` exist and are continuous),
* a speed profile ``s(t)`` made of constant-speed phases and quintic
  "smoothstep" speed transitions (continuous acceleration and jerk, never
  reversing, exactly at rest during stops),
* small roll, pitch and heave: body roll from the lateral acceleration, pitch
  from braking and accelerating, and road vibration that scales with speed
  (so the vehicle is perfectly still when stopped).

Heading comes from the path tangent (defined even at rest), attitude is
``R_WB = Rz(yaw) Ry(pitch) Rx(roll)`` and the body angular rate follows from
the Euler-angle rates in closed form.  Times are seconds since the session
start (float); the caller keeps the integer-nanosecond clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import numpy as np
from scipy.interpolate import BSpline


@dataclass(frozen=True)
class Kinematics:
    """Exact body kinematics at N times (world frame W, body frame B)."""

    t: np.ndarray
    """(N,) seconds since the session start."""
    p_W_B: np.ndarray
    """(N, 3) position of the body origin, m."""
    v_W_B: np.ndarray
    """(N, 3) velocity in W, m/s."""
    a_W_B: np.ndarray
    """(N, 3) acceleration in W (gravity not included), m/s²."""
    R_W_B: np.ndarray
    """(N, 3, 3) attitude."""
    w_B: np.ndarray
    """(N, 3) angular velocity of B with respect to W, in B, rad/s."""


class Trajectory(Protocol):
    """Anything the IMU and the sensors can be simulated along."""

    def kinematics(self, t: np.ndarray) -> Kinematics:
        """Exact kinematics at the times ``t`` (seconds)."""
        ...


@dataclass(frozen=True)
class StaticTrajectory:
    """A body at rest: the record the IMU noise is characterised on (Allan deviation)."""

    R_W_B: np.ndarray
    p_W_B: np.ndarray

    def kinematics(self, t: np.ndarray) -> Kinematics:
        n = np.asarray(t).shape[0]
        zeros = np.zeros((n, 3))
        return Kinematics(
            t=np.asarray(t, dtype=float),
            p_W_B=np.tile(self.p_W_B, (n, 1)),
            v_W_B=zeros,
            a_W_B=zeros.copy(),
            R_W_B=np.tile(self.R_W_B, (n, 1, 1)),
            w_B=zeros.copy(),
        )


def _smoothstep(x: np.ndarray) -> tuple[np.ndarray, ...]:
    """Quintic smoothstep ``S`` with its integral and first two derivatives on [0, 1]."""
    x2 = x * x
    integral = x2 * x2 * (2.5 - 3.0 * x + x2)
    value = x2 * x * (10.0 - 15.0 * x + 6.0 * x2)
    d1 = 30.0 * x2 * (1.0 - x) ** 2
    d2 = 60.0 * x * (1.0 - x) * (1.0 - 2.0 * x)
    return integral, value, d1, d2


PEAK_SLOPE = 1.875
"""Largest derivative of the smoothstep: a transition of Δv over T peaks at 1.875·Δv/T."""


@dataclass(frozen=True)
class SpeedProfile:
    """Arc length over time: phases that each blend speed ``v0`` into ``v1`` over ``duration``.

    A phase with ``v0 == v1`` is a cruise (or a stop when both are zero).  The
    blend is a quintic smoothstep, so acceleration and jerk are continuous
    and the speed stays between ``v0`` and ``v1`` (never negative).
    """

    t0: np.ndarray
    duration: np.ndarray
    v0: np.ndarray
    v1: np.ndarray
    s0: np.ndarray

    @property
    def end_time(self) -> float:
        return float(self.t0[-1] + self.duration[-1])

    def evaluate(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """``s, ds/dt, d²s/dt², d³s/dt³`` at ``t`` (after the last phase: its final speed)."""
        t = np.asarray(t, dtype=float)
        i = np.clip(np.searchsorted(self.t0, t, side="right") - 1, 0, self.t0.shape[0] - 1)
        T = self.duration[i]
        tau = t - self.t0[i]
        x = np.clip(tau / T, 0.0, 1.0)
        dv = self.v1[i] - self.v0[i]
        integral, value, d1, d2 = _smoothstep(x)
        beyond = np.maximum(tau - T, 0.0)
        s = self.s0[i] + self.v0[i] * (tau - beyond) + dv * T * integral + self.v1[i] * beyond
        return s, self.v0[i] + dv * value, dv * d1 / T, dv * d2 / (T * T)


@dataclass(frozen=True)
class PlanarPath:
    """The route's centre line ``c(s) = (x, y)``: quintic B-splines in arc length.

    A long route is a chain of splines, spline ``j`` serving from ``starts[j]``
    on; each was fitted on a window that overlaps its neighbours' by far more
    than an interpolating spline's end effects reach, so where one hands over
    to the next they agree (with their derivatives) to machine precision.
    """

    splines: tuple[BSpline, ...]
    starts: np.ndarray
    length: float

    def evaluate(self, s: np.ndarray) -> tuple[np.ndarray, ...]:
        """``c, c', c'', c'''`` at arc lengths ``s``, each (N, 2)."""
        s = np.asarray(s, dtype=float)
        j = np.clip(np.searchsorted(self.starts, s, side="right") - 1, 0, len(self.splines) - 1)
        if j.size and np.all(j == j[0]):
            return tuple(self.splines[j[0]](s, nu=k) for k in range(4))
        out = tuple(np.empty((s.shape[0], 2)) for _ in range(4))
        for index in np.unique(j):
            m = j == index
            for k in range(4):
                out[k][m] = self.splines[index](s[m], nu=k)
        return out


@dataclass(frozen=True)
class Sway:
    """Small attitude and height motion of the body on its suspension.

    Roll follows the lateral acceleration, pitch the longitudinal one, and a
    few road-vibration sinusoids (roll, pitch, heave) are scaled by
    ``speed / reference_speed``, so that they vanish at rest.
    """

    body_height: float
    """Height of the body origin (the IMU) above the road, m."""
    roll_per_lateral_accel: float
    """rad per m/s² of lateral (centripetal) acceleration."""
    pitch_per_longitudinal_accel: float
    """rad per m/s² of braking (nose down when braking)."""
    reference_speed: float
    amplitudes: np.ndarray
    """(3, K) roll (rad), pitch (rad) and heave (m) amplitudes at ``reference_speed``."""
    angular_frequencies: np.ndarray
    """(3, K) rad/s."""
    phases: np.ndarray
    """(3, K) rad."""

    def vibration(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Roll, pitch, heave vibration at reference speed and their first two derivatives,
        each (3, N)."""
        arg = self.angular_frequencies[:, :, None] * t[None, None, :] + self.phases[:, :, None]
        amp = self.amplitudes[:, :, None]
        w = self.angular_frequencies[:, :, None]
        sin, cos = np.sin(arg), np.cos(arg)
        return (
            (amp * sin).sum(axis=1),
            (amp * w * cos).sum(axis=1),
            -(amp * w * w * sin).sum(axis=1),
        )


@dataclass(frozen=True)
class VehicleTrajectory:
    """A ground vehicle following ``path`` with ``speed``, swaying as ``sway`` says."""

    path: PlanarPath
    speed: SpeedProfile
    sway: Sway

    @property
    def duration_s(self) -> float:
        return self.speed.end_time

    def kinematics(self, t: np.ndarray) -> Kinematics:
        t = np.asarray(t, dtype=float)
        s, sd, sdd, sddd = self.speed.evaluate(t)
        if np.any(s > self.path.length + 1e-6):
            raise ValueError("trajectory evaluated beyond the end of its route")
        c, c1, c2, c3 = self.path.evaluate(s)
        q2 = c1[:, 0] ** 2 + c1[:, 1] ** 2
        norm = np.sqrt(q2)
        cos_yaw, sin_yaw = c1[:, 0] / norm, c1[:, 1] / norm
        cross = c1[:, 0] * c2[:, 1] - c1[:, 1] * c2[:, 0]
        cross_d = c1[:, 0] * c3[:, 1] - c1[:, 1] * c3[:, 0]
        yaw_per_s = cross / q2
        yaw_per_s_d = (cross_d * q2 - cross * 2.0 * (c1 * c2).sum(axis=1)) / (q2 * q2)
        yaw_rate = yaw_per_s * sd

        sw = self.sway
        vib, vib_d, vib_dd = sw.vibration(t)
        m, m_d, m_dd = sd / sw.reference_speed, sdd / sw.reference_speed, sddd / sw.reference_speed
        lateral = yaw_per_s * sd * sd
        lateral_d = yaw_per_s_d * sd**3 + 2.0 * yaw_per_s * sd * sdd
        roll = sw.roll_per_lateral_accel * lateral + m * vib[0]
        roll_d = sw.roll_per_lateral_accel * lateral_d + m_d * vib[0] + m * vib_d[0]
        pitch = -sw.pitch_per_longitudinal_accel * sdd + m * vib[1]
        pitch_d = -sw.pitch_per_longitudinal_accel * sddd + m_d * vib[1] + m * vib_d[1]
        z = sw.body_height + m * vib[2]
        z_d = m_d * vib[2] + m * vib_d[2]
        z_dd = m_dd * vib[2] + 2.0 * m_d * vib_d[2] + m * vib_dd[2]

        n = t.shape[0]
        p = np.column_stack([c, z])
        v = np.column_stack([c1 * sd[:, None], z_d])
        a = np.column_stack([c2 * (sd * sd)[:, None] + c1 * sdd[:, None], z_dd])
        R = _rotation_zyx(cos_yaw, sin_yaw, pitch, roll)
        sr, cr, sp, cp = np.sin(roll), np.cos(roll), np.sin(pitch), np.cos(pitch)
        w = np.empty((n, 3))
        w[:, 0] = roll_d - yaw_rate * sp
        w[:, 1] = pitch_d * cr + yaw_rate * cp * sr
        w[:, 2] = -pitch_d * sr + yaw_rate * cp * cr
        return Kinematics(t=t, p_W_B=p, v_W_B=v, a_W_B=a, R_W_B=R, w_B=w)


@dataclass(frozen=True)
class SegmentTrajectory:
    """The part of a longer drive that starts ``offset_s`` into it: a session cut out of a
    long recording, whose first sample may fall in a turn or while braking.  Times are
    seconds since the segment's start; the drive's own clock is ``t + offset_s``."""

    drive: VehicleTrajectory
    offset_s: float

    @property
    def duration_s(self) -> float:
        return self.drive.duration_s - self.offset_s

    def kinematics(self, t: np.ndarray) -> Kinematics:
        t = np.asarray(t, dtype=float)
        k = self.drive.kinematics(t + self.offset_s)
        return Kinematics(
            t=t, p_W_B=k.p_W_B, v_W_B=k.v_W_B, a_W_B=k.a_W_B, R_W_B=k.R_W_B, w_B=k.w_B
        )


def _rotation_zyx(
    cos_yaw: np.ndarray, sin_yaw: np.ndarray, pitch: np.ndarray, roll: np.ndarray
) -> np.ndarray:
    """``Rz(yaw) Ry(pitch) Rx(roll)`` for N angles, (N, 3, 3)."""
    cy, sy = cos_yaw, sin_yaw
    cp, sp = np.cos(pitch), np.sin(pitch)
    cr, sr = np.cos(roll), np.sin(roll)
    R = np.empty((cy.shape[0], 3, 3))
    R[:, 0, 0] = cy * cp
    R[:, 0, 1] = cy * sp * sr - sy * cr
    R[:, 0, 2] = cy * sp * cr + sy * sr
    R[:, 1, 0] = sy * cp
    R[:, 1, 1] = sy * sp * sr + cy * cr
    R[:, 1, 2] = sy * sp * cr - cy * sr
    R[:, 2, 0] = -sp
    R[:, 2, 1] = cp * sr
    R[:, 2, 2] = cp * cr
    return R

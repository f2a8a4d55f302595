"""A standstill anywhere early in the data, carried back to the session's first keyframe.

A vehicle at rest gives the best initialisation there is: roll and pitch from
the mean specific force, the gyro bias from the mean rate, a velocity known to
be zero.  A recording rarely starts at rest, but it often stops early (a
junction, a light).  When it does, the standstill's state is moved back to the
first keyframe with the IMU alone, inverting the preintegrated motion between
them (GTSAM's ``NavState`` prediction, solved for the earlier state):

``R_0 = R_s ΔR_0s^T``, ``v_0 = v_s − g t − R_0 Δv_0s``,
``p_0 = p_s − v_0 t − ½ g t² − R_0 Δp_0s``.

Over the few seconds this spans, the error is that of a strapdown INS started
from rest: the gyro bias is the measured one, and the accelerometer bias that
the alignment hid in the tilt stays hidden while the heading does not change
much; the velocity prior is widened by ``accel_bias_sigma · t`` all the same.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import gtsam
import numpy as np
from hybridnav.stages.fuse.config import InitSettings
from hybridnav.stages.fuse.imu import ImuTimeline


@dataclass(frozen=True)
class StaticWindow:
    """A window of IMU data that passed the standstill test."""

    t_ns: int
    """Start of the window."""
    gyro_mean: np.ndarray
    accel_mean: np.ndarray


def is_static(gyro: np.ndarray, accel: np.ndarray, gravity: float, s: InitSettings) -> bool:
    """The standstill test: the gyro reads almost nothing and both norms are steady."""
    return bool(
        gyro.shape[0] >= 2
        and np.linalg.norm(gyro.mean(axis=0)) < s.static_gyro_rad_s
        and np.std(np.linalg.norm(gyro, axis=1)) < s.static_gyro_rad_s
        and np.std(np.linalg.norm(accel, axis=1)) < s.static_accel_m_s2
        and abs(np.linalg.norm(accel.mean(axis=0)) - gravity) < s.static_accel_m_s2
    )


SETTLE_STEPS = 4
"""After the first standstill window, this many half-window steps more are tried and the
steadiest kept: the first one to pass the test often holds the end of the braking (a
deceleration of 0.04 m/s² there is 0.24° of pitch)."""


def find_static_window(
    timeline: ImuTimeline,
    t0_ns: int,
    gravity: float,
    s: InitSettings,
    moved: Callable[[int, int], bool] = lambda a, b: False,
) -> StaticWindow | None:
    """The steadiest ``window_s`` window (least accelerometer-norm spread) of the first run
    of windows starting within ``static_search_s`` of ``t0`` (on a grid of half windows)
    that pass the standstill test and in which ``moved`` (the laser's check) sees no
    motion, or None."""
    window = round(s.window_s * 1e9)
    step = max(window // 2, 1)
    last = min(t0_ns + round(s.static_search_s * 1e9), timeline.end_ns - window)
    best: tuple[float, StaticWindow] | None = None
    for t in range(t0_ns, last + 1, step):
        gyro, accel = timeline.static_window(t, t + window)
        if not (is_static(gyro, accel, gravity, s) and not moved(t, t + window)):
            if best is not None:
                break
            continue
        steadiness = float(np.std(np.linalg.norm(accel, axis=1)))
        if best is None or steadiness < best[0]:
            best = (steadiness, StaticWindow(t, gyro.mean(axis=0), accel.mean(axis=0)))
        if (t - best[1].t_ns) >= SETTLE_STEPS * step:
            break
    return None if best is None else best[1]


def tilt_from_force(f: np.ndarray) -> tuple[float, float]:
    """Roll and pitch of a body whose accelerometer reads ``f`` at rest (it points up)."""
    return math.atan2(f[1], f[2]), math.atan2(-f[0], math.hypot(f[1], f[2]))


@dataclass(frozen=True)
class CarriedBack:
    """The standstill's state moved to the first keyframe."""

    R_W_B: np.ndarray
    """Attitude at t0 in a world frame whose yaw is that of the standstill."""
    v_W: np.ndarray
    p_W: np.ndarray
    """Position at t0 relative to the standstill's position."""
    seconds: float
    """How far back it was carried."""


def carry_back(
    timeline: ImuTimeline,
    params: gtsam.PreintegrationCombinedParams,
    window: StaticWindow,
    t0_ns: int,
) -> CarriedBack:
    """The state at ``t0`` of a body that is at rest at ``window.t_ns`` (yaw 0 there)."""
    roll, pitch = tilt_from_force(window.accel_mean)
    R_s = gtsam.Rot3.Ypr(0.0, pitch, roll).matrix()
    seconds = (window.t_ns - t0_ns) * 1e-9
    if window.t_ns == t0_ns:
        return CarriedBack(R_s, np.zeros(3), np.zeros(3), 0.0)
    bias = gtsam.imuBias.ConstantBias(np.zeros(3), window.gyro_mean)
    pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
    timeline.integrate(pim, timeline.span(t0_ns, window.t_ns))
    g = np.asarray(params.n_gravity)
    R_0 = R_s @ pim.deltaRij().matrix().T
    v_0 = -g * seconds - R_0 @ pim.deltaVij()
    p_0 = -v_0 * seconds - 0.5 * g * seconds**2 - R_0 @ pim.deltaPij()
    return CarriedBack(R_0, v_0, p_0, seconds)

"""IMU preintegration between arbitrary times, with gaps found and counted.

A sample is the rate at its own instant (what the simulator writes, and what
VINS-Mono and ORB-SLAM3 assume when they integrate the mean of two consecutive
samples).  Between two samples the signal is taken as linear, and each piece of
an interval is integrated with the interpolated value at its middle: over a
whole sample interval, the mean of its two samples.  GTSAM's
``integrateMeasurement`` turns a piece's specific force into the preintegration
frame with the rotation at the piece's start; the force is handed over turned
by half the piece's rotation, so that it meets the rotation at the piece's middle
(the strapdown algorithms' sculling correction, to first order).

Holding each sample until the next one (zero-order hold, GTSAM's examples) lags
the integrated motion by half a sample, 2.5 ms at 200 Hz.  Dead reckoning on a
noise-free simulated session (urban seed 1, from the true initial state) was
37 mm off after 29 s with the hold and 45 mm with the mean of two samples alone
(a turn at 0.6 rad/s leaves a 7 mm/s velocity error), and 0.41 mm with both.

An interval is cut at any time, so keyframes need not fall on IMU samples.  The
noise densities are Kalibr's continuous-time figures of ``imu0/sensor.yaml``,
which is what ``PreintegrationCombinedParams`` expects.
"""

from __future__ import annotations

from dataclasses import dataclass

import gtsam
import numpy as np
from hybridnav.datasets.dataset import ImuArrays
from hybridnav.datasets.geometry import is_rigid
from hybridnav.datasets.sensors import ImuConfig
from hybridnav.stages.fuse.config import ImuSettings
from scipy.spatial.transform import Rotation


def preintegration_params(
    imu: ImuConfig, gravity: float, settings: ImuSettings, inflate: float = 1.0
) -> gtsam.PreintegrationCombinedParams:
    """GTSAM's combined-preintegration parameters for a z-up world and this IMU.

    Args:
        imu: the IMU's noise densities and mounting ``T_BS``.
        gravity: magnitude of gravity (the world's gravity is ``(0, 0, -g)``).
        settings: scales applied to the densities.
        inflate: extra factor on every white-noise density (used across IMU gaps).
    """
    params = gtsam.PreintegrationCombinedParams.MakeSharedU(gravity)
    white = settings.noise_scale * inflate
    walk = settings.random_walk_scale * inflate
    eye = np.eye(3)
    params.setAccelerometerCovariance(eye * (white * imu.accelerometer_noise_density) ** 2)
    params.setGyroscopeCovariance(eye * (white * imu.gyroscope_noise_density) ** 2)
    params.setBiasAccCovariance(eye * (walk * imu.accelerometer_random_walk) ** 2)
    params.setBiasOmegaCovariance(eye * (walk * imu.gyroscope_random_walk) ** 2)
    params.setIntegrationCovariance(eye * (inflate * settings.integration_sigma) ** 2)
    if not np.allclose(imu.T_BS, np.eye(4)):
        if not is_rigid(imu.T_BS):
            raise ValueError("IMU T_BS is not rigid")
        params.setBodyPSensor(gtsam.Pose3(imu.T_BS))
    return params


@dataclass(frozen=True)
class Span:
    """The pieces of IMU data covering ``[t_a, t_b)``: their durations (s), the values
    integrated over each (the gyro at the piece's middle, the accelerometer there turned
    by half the piece's rotation), and the time each piece ends."""

    dt: np.ndarray
    accel: np.ndarray
    gyro: np.ndarray
    end_ns: np.ndarray
    longest_s: float
    """Longest interval between samples: a gap when it exceeds the settings' ``max_gap_s``."""


class ImuTimeline:
    """Random access to an IMU stream in time, for preintegration and propagation."""

    def __init__(self, imu: ImuArrays) -> None:
        if imu.t_ns.size < 2:
            raise ValueError("fewer than two IMU samples")
        self.imu = imu
        self.t_ns = imu.t_ns

    @property
    def start_ns(self) -> int:
        return int(self.t_ns[0])

    @property
    def end_ns(self) -> int:
        """The last sample's time: nothing is known after it."""
        return int(self.t_ns[-1])

    def span(self, t_a_ns: int, t_b_ns: int) -> Span:
        """The pieces between two times inside the stream: one per sample interval, the
        first and last cut at ``t_a`` and ``t_b``."""
        if not self.start_ns <= t_a_ns <= t_b_ns <= self.end_ns:
            raise ValueError(f"span {t_a_ns}..{t_b_ns} outside the IMU data")
        last_sample = self.t_ns.size - 1
        first = int(np.searchsorted(self.t_ns, t_a_ns, side="right")) - 1
        last = int(np.searchsorted(self.t_ns, t_b_ns, side="left"))
        k = np.arange(first, last)
        after = np.minimum(k + 1, last_sample)
        starts = np.maximum(self.t_ns[k], t_a_ns)
        ends = np.minimum(self.t_ns[after], t_b_ns)
        keep = ends > starts
        k, after, starts, ends = k[keep], after[keep], starts[keep], ends[keep]
        length = (self.t_ns[after] - self.t_ns[k]).astype(float)
        middle = (starts - self.t_ns[k]) + 0.5 * (ends - starts)
        frac = np.divide(middle, length, out=np.zeros(k.size), where=length > 0)[:, None]
        accel, gyro = self.imu.accel, self.imu.gyro
        gaps = np.diff(self.t_ns[max(first, 0) : last + 1]) * 1e-9
        dt = (ends - starts) * 1e-9
        omega = (1.0 - frac) * gyro[k] + frac * gyro[after]
        force = (1.0 - frac) * accel[k] + frac * accel[after]
        return Span(
            dt=dt,
            accel=Rotation.from_rotvec(omega * (0.5 * dt)[:, None]).apply(force),
            gyro=omega,
            end_ns=ends,
            longest_s=float(gaps.max()) if gaps.size else 0.0,
        )

    def integrate(self, pim: gtsam.PreintegratedCombinedMeasurements, span: Span) -> None:
        """Add the span's pieces to a preintegration."""
        for force, omega, dt in zip(span.accel, span.gyro, span.dt, strict=True):
            pim.integrateMeasurement(force, omega, float(dt))

    def propagate(
        self,
        state: gtsam.NavState,
        bias: gtsam.imuBias.ConstantBias,
        params: gtsam.PreintegrationCombinedParams,
        t_a_ns: int,
        t_b_ns: int,
        decimation: int = 1,
    ) -> tuple[np.ndarray, list[gtsam.NavState]]:
        """States at the IMU sample times in ``(t_a, t_b]`` predicted from ``state`` at ``t_a``.

        Every ``decimation``-th sample time is kept, and ``t_b`` itself always.
        """
        span = self.span(t_a_ns, t_b_ns)
        pim = gtsam.PreintegratedCombinedMeasurements(params, bias)
        times, states = [], []
        for n, (force, omega, dt, t) in enumerate(
            zip(span.accel, span.gyro, span.dt, span.end_ns, strict=True)
        ):
            pim.integrateMeasurement(force, omega, float(dt))
            if t == t_b_ns or (n + 1) % decimation == 0:
                times.append(int(t))
                states.append(pim.predict(state, bias))
        return np.asarray(times, dtype=np.int64), states

    def static_window(self, t_a_ns: int, t_b_ns: int) -> tuple[np.ndarray, np.ndarray]:
        """Gyro and accelerometer samples whose times lie in ``[t_a, t_b]``."""
        sel = (self.t_ns >= t_a_ns) & (self.t_ns <= t_b_ns)
        return self.imu.gyro[sel], self.imu.accel[sel]

    def gaps(self, max_gap_s: float) -> np.ndarray:
        """Indices k whose interval to sample k+1 is longer than ``max_gap_s``."""
        return np.flatnonzero(np.diff(self.t_ns) * 1e-9 > max_gap_s)

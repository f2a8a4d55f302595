"""The initial state of the graph: from rest, from a later standstill, or in motion.

What is assumed, and said in the notes of every run (decision 21,
``docs/fusion-initialisation.md``):

* ``static``: the first ``window_s`` of IMU data passes the standstill test
  (``static_start.is_static``): roll and pitch from the mean specific force
  (it points opposite to gravity), the mean gyro is the gyro bias, velocity
  zero with a tight prior.  An IMU cannot tell a straight drive at constant
  speed from standstill; such a start is taken as static.
* ``static_later``: a standstill starting within ``static_search_s``: its state
  carried back to the first keyframe by the IMU (``static_start.carry_back``).
* ``dynamic``: no standstill, but the laser's first scans and the IMU solved
  jointly for velocity, roll, pitch and bias (``dynamic_init.py``), accepted
  when its quality passes; the prior is its marginal, widened.
* ``moving``: none of these (no laser, or a solve that did not pass): roll
  and pitch from the mean specific force with a loose prior, velocity zero
  with a loose prior: the laser or camera must observe it.
* yaw zero and position at the origin (the world frame is the initial pose;
  or the ground truth's first yaw and position, to share its frame), unless
  GNSS fixes are used: then the in-motion alignment of ``alignment.py`` gives
  attitude, position and velocity from the first fixes (no motion model).
  If it fails, yaw and position get loose priors.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import gtsam
import numpy as np
from hybridnav.datasets.geometry import make_T
from hybridnav.datasets.gnss import GnssFixes
from hybridnav.stages.fuse.alignment import gnss_alignment
from hybridnav.stages.fuse.config import InitSettings, ScanMatchSettings
from hybridnav.stages.fuse.dynamic_init import EarlyScans, dynamic_initialisation, laser_moved
from hybridnav.stages.fuse.imu import ImuTimeline
from hybridnav.stages.fuse.static_start import (
    carry_back,
    find_static_window,
    is_static,
    tilt_from_force,
)
from scipy.spatial.transform import Rotation

START_CONDITIONS = ("static", "static_later", "dynamic", "moving")
"""How the first keyframe's state was found, best first (``InitialState.start``)."""


@dataclass(frozen=True)
class InitialState:
    """State and prior of the first keyframe."""

    t_ns: int
    pose: gtsam.Pose3
    velocity: np.ndarray
    bias: gtsam.imuBias.ConstantBias
    pose_covariance: np.ndarray
    """6x6 in GTSAM's Pose3 tangent (rotation, translation; body frame)."""
    velocity_sigma: float
    bias_sigmas: np.ndarray
    """(6,) accelerometer then gyro, as ``imuBias.ConstantBias`` orders them."""
    static: bool
    notes: list[str] = field(default_factory=list)
    start: str = "static"
    """One of ``START_CONDITIONS`` (or ``gnss`` when the GNSS/IMU alignment gave it)."""
    velocity_covariance: np.ndarray | None = None
    """3×3 prior covariance of the velocity when not isotropic (the initialisation in motion:
    a horizontal laser leaves the vertical velocity loose); else ``velocity_sigma``."""
    quality: dict = field(default_factory=dict)
    """What decided the start and how well it is known (JSON-ready numbers)."""


def session_start(
    timeline: ImuTimeline, max_gap_s: float, window_s: float
) -> tuple[int, str | None]:
    """First IMU time followed by ``window_s`` of gap-free data (leading fragments dropped)."""
    gaps = timeline.gaps(max_gap_s)
    start = timeline.start_ns
    for k in gaps:
        if (int(timeline.t_ns[k]) - start) * 1e-9 < window_s:
            start = int(timeline.t_ns[k + 1])
    if start == timeline.start_ns:
        return start, None
    dropped = (start - timeline.start_ns) * 1e-9
    return start, f"initialisation skips the first {dropped:.3f} s of IMU data (gap before it)"


def _yaw(R: np.ndarray) -> float:
    return math.atan2(R[1, 0], R[0, 0])


def _reyaw(R: np.ndarray, v: np.ndarray, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Turn a state about the vertical so that its heading is ``yaw`` (the gauge)."""
    Rz = Rotation.from_euler("z", yaw - _yaw(R)).as_matrix()
    return Rz @ R, Rz @ v


def _reyaw_cov(R: np.ndarray, cov: np.ndarray | None, yaw: float) -> np.ndarray | None:
    """A velocity covariance turned as ``_reyaw`` turns the velocity."""
    if cov is None:
        return None
    Rz = Rotation.from_euler("z", yaw - _yaw(R)).as_matrix()
    return Rz @ cov @ Rz.T


@dataclass(frozen=True)
class _Start:
    """The tilt, velocity and gyro bias of the first keyframe before the gauge and GNSS."""

    kind: str
    R: np.ndarray
    velocity: np.ndarray
    bias: gtsam.imuBias.ConstantBias
    tilt_sigma: float
    velocity_sigma: float
    quality: dict
    notes: list[str]
    velocity_covariance: np.ndarray | None = None


def _choose_start(
    timeline: ImuTimeline,
    params: gtsam.PreintegrationCombinedParams,
    t0_ns: int,
    gravity: float,
    s: InitSettings,
    early: EarlyScans | None,
    scan_settings: ScanMatchSettings | None,
) -> _Start:
    gyro, accel = timeline.static_window(t0_ns, t0_ns + round(s.window_s * 1e9))
    if accel.shape[0] < 2:
        raise ValueError("fewer than two IMU samples in the initialisation window")
    f = accel.mean(axis=0)
    roll, pitch = tilt_from_force(f)
    static = is_static(gyro, accel, gravity, s)
    notes = [
        f"gravity alignment over {s.window_s:g} s: roll {math.degrees(roll):.2f}°, "
        f"pitch {math.degrees(pitch):.2f}°, |f| = {np.linalg.norm(f):.3f} m/s² "
        f"(g = {gravity:.5f}); window {'static' if static else 'NOT static'}"
    ]
    R_force = Rotation.from_euler("ZYX", [0.0, pitch, roll]).as_matrix()

    def moved(t_a: int, t_b: int) -> bool:
        if early is None or scan_settings is None:
            return False
        seen = laser_moved(early, t_a, t_b, scan_settings, s.static_laser_speed_m_s)
        return seen is None or seen  # a laser without scans there cannot confirm rest

    if static and moved(t0_ns, t0_ns + round(s.window_s * 1e9)):
        static = False
        notes.append("the IMU reads a standstill but the laser moved: not static")
    if static:
        bias = gtsam.imuBias.ConstantBias(np.zeros(3), gyro.mean(axis=0))
        return _Start(
            "static",
            R_force,
            np.zeros(3),
            bias,
            s.tilt_sigma_rad,
            s.velocity_sigma_static,
            {"window_start_s": 0.0},
            notes,
        )
    window = None
    if s.static_search_s > 0:
        window = find_static_window(timeline, t0_ns, gravity, s, moved)
    if window is not None:
        back = carry_back(timeline, params, window, t0_ns)
        sigma_v = s.velocity_sigma_static + s.accel_bias_sigma * back.seconds
        notes.append(
            f"standstill {back.seconds:.2f} s after the first keyframe: its attitude and gyro "
            f"bias carried back by the IMU (speed {np.linalg.norm(back.v_W):.2f} m/s, "
            f"σ {sigma_v:.2f} m/s)"
        )
        bias = gtsam.imuBias.ConstantBias(np.zeros(3), window.gyro_mean)
        return _Start(
            "static_later",
            back.R_W_B,
            back.v_W,
            bias,
            s.tilt_sigma_rad,
            sigma_v,
            {"window_start_s": round(back.seconds, 3)},
            notes,
        )
    refusal = "no laser scans"
    if early is not None and scan_settings is not None:
        solved = dynamic_initialisation(timeline, params, t0_ns, R_force, early, s, scan_settings)
        if isinstance(solved, str):
            refusal = solved
        else:
            q = solved.quality
            quality = {
                "scans": q.scans,
                "matches_accepted": q.matches_accepted,
                "tilt_sigma_deg": round(q.tilt_sigma_deg, 4),
                "speed_sigma_m_s": round(q.speed_sigma_m_s, 4),
                "imu_chi2_per_dof": round(q.imu_chi2_per_dof, 3),
                "laser_chi2_per_dof": round(q.laser_chi2_per_dof, 3),
            }
            problems = q.problems(s)
            if not problems:
                k = s.dynamic_prior_inflation
                notes.append(
                    f"initialisation in motion from {q.scans} scans and the IMU: speed "
                    f"{np.linalg.norm(solved.v_W):.2f} m/s (σ {q.speed_sigma_m_s:.3f}), tilt "
                    f"σ {q.tilt_sigma_deg:.3f}°, {q.matches_accepted} matches"
                )
                floor = np.eye(3) * s.velocity_sigma_static**2
                return _Start(
                    "dynamic",
                    solved.R_W_B,
                    solved.v_W,
                    solved.bias,
                    max(k * solved.tilt_sigma_rad, s.tilt_sigma_rad / 10.0),
                    max(k * q.speed_sigma_m_s, s.velocity_sigma_static),
                    quality,
                    notes,
                    k * k * solved.velocity_covariance + floor,
                )
            refusal = "; ".join(problems)
            quality = {**quality, "refused": refusal}
            return _moving(R_force, s, {"dynamic": quality}, notes, refusal)
    return _moving(R_force, s, {}, notes, refusal)


def _moving(R: np.ndarray, s: InitSettings, quality: dict, notes: list[str], why: str) -> _Start:
    notes.append(
        f"moving start, initialisation in motion not possible ({why}): roll and pitch from the "
        "mean specific force, velocity unknown (zero, loose prior)"
    )
    return _Start(
        "moving",
        R,
        np.zeros(3),
        gtsam.imuBias.ConstantBias(),
        s.tilt_sigma_moving_rad,
        s.velocity_sigma_moving,
        quality,
        notes,
    )


def initial_state(
    timeline: ImuTimeline,
    params: gtsam.PreintegrationCombinedParams,
    t0_ns: int,
    gravity: float,
    settings: InitSettings,
    gnss: GnssFixes | None = None,
    gauge: np.ndarray | None = None,
    early: EarlyScans | None = None,
    scan_settings: ScanMatchSettings | None = None,
) -> InitialState:
    """Initial state at ``t0`` from the data after it (see the module's docstring).

    Args:
        gauge: a ``T_W_B`` whose yaw and position define the world frame instead of
            yaw 0 at the origin (the ground truth's first pose, so that outputs are
            in the truth's frame).  Only these four unobservable numbers are taken.
        early: the laser's first scans, for the initialisation in motion.
    """
    start = _choose_start(timeline, params, t0_ns, gravity, settings, early, scan_settings)
    notes = list(start.notes)
    R, velocity = _reyaw(start.R, start.velocity, 0.0)
    velocity_cov = _reyaw_cov(start.R, start.velocity_covariance, 0.0)
    tilt_sigma, velocity_sigma = start.tilt_sigma, start.velocity_sigma
    yaw_sigma = settings.yaw_sigma_rad
    position, position_sigma = np.zeros(3), settings.position_sigma_m
    gyro_bias = np.asarray(start.bias.gyroscope())
    kind = start.kind
    if gauge is not None and (gnss is None or not len(gnss)):
        yaw = _yaw(gauge)
        velocity_cov = _reyaw_cov(R, velocity_cov, yaw)
        R, velocity = _reyaw(R, velocity, yaw)
        position = np.asarray(gauge[:3, 3], dtype=float)
        notes.append(
            f"world frame: yaw {math.degrees(yaw):.2f}° and position of the ground truth's "
            "first pose (the gauge only: roll, pitch, velocity and biases are estimated)"
        )
    if gnss is not None and len(gnss):
        # The fixes carry the position (a GPSFactor sits on the first keyframe); the
        # prior only keeps the first solve well posed.
        position, position_sigma = gnss.p_W[0], settings.position_sigma_unknown_m
        yaw_sigma = settings.yaw_sigma_unknown_rad
        fit = gnss_alignment(
            timeline,
            params,
            t0_ns,
            gnss,
            settings.gnss_window_s,
            R,
            gyro_bias,
            settings.alignment_max_residual_m,
        )
        if fit is None:
            notes.append("GNSS/IMU alignment: fewer than 4 fixes in its window, yaw unknown")
        elif fit.problem is not None:
            notes.append(f"GNSS/IMU alignment rejected ({fit.problem}): yaw unknown")
        else:
            R, velocity = fit.R_W_B, fit.v_W
            tilt_sigma, yaw_sigma = settings.tilt_sigma_gnss_rad, settings.yaw_sigma_gnss_rad
            velocity_sigma, velocity_cov = settings.velocity_sigma_gnss, None
            kind = "gnss" if start.kind == "moving" else start.kind
            ypr = Rotation.from_matrix(R).as_euler("ZYX", degrees=True)
            notes.append(
                f"GNSS/IMU alignment over {fit.fixes} fixes: yaw {ypr[0]:.1f}°, pitch "
                f"{ypr[1]:.2f}°, roll {ypr[2]:.2f}°, speed {np.linalg.norm(velocity):.2f} m/s, "
                f"residual {fit.residual_rms_m:.2f} m"
            )
    cov_rot_W = np.diag([tilt_sigma**2, tilt_sigma**2, yaw_sigma**2])
    covariance = np.zeros((6, 6))
    covariance[:3, :3] = R.T @ cov_rot_W @ R
    covariance[3:, 3:] = np.eye(3) * position_sigma**2
    ypr = Rotation.from_matrix(R).as_euler("ZYX", degrees=True)
    quality = {
        **start.quality,
        "roll_deg": round(float(ypr[2]), 4),
        "pitch_deg": round(float(ypr[1]), 4),
        "speed_m_s": round(float(np.linalg.norm(velocity)), 4),
        "prior_tilt_sigma_deg": round(math.degrees(tilt_sigma), 4),
        "prior_velocity_sigma_m_s": round(float(velocity_sigma), 4),
    }
    return InitialState(
        t_ns=t0_ns,
        pose=gtsam.Pose3(make_T(R, position)),
        velocity=velocity,
        bias=gtsam.imuBias.ConstantBias(np.zeros(3), gyro_bias),
        pose_covariance=covariance,
        velocity_sigma=velocity_sigma,
        bias_sigmas=np.array([settings.accel_bias_sigma] * 3 + [settings.gyro_bias_sigma] * 3),
        static=start.kind == "static",
        notes=notes,
        start=kind,
        quality=quality,
        velocity_covariance=velocity_cov,
    )

"""Initialisation in motion: velocity, gravity direction and gyro bias from laser and IMU.

A moving vehicle's IMU alone cannot tell gravity from acceleration, nor give
the velocity.  The hybrid sensor's laser can: scan-to-scan motion is metric.
Over the first ``dynamic_window_s`` every scan is matched to the one before it
(ICP from a constant-velocity guess, the first from rest), and a small factor
graph is solved with GTSAM's Levenberg–Marquardt:

* one node per scan (its mid time) and one at the first keyframe, each a pose
  and a velocity, chained by ``ImuFactor`` preintegrations sharing one bias (constant
  over two seconds; a bias chain at the scan rate is too stiff for the marginals);
* the scan matches as between factors (the front end's ``between_factor``,
  planar information, loose out of the laser's plane);
* a prior on the first keyframe's yaw and position only (the gauge), a loose
  one on its roll and pitch around the mean specific force, the bias priors.

Because the laser fixes how far the body moved between scans, the IMU's
specific force minus that acceleration is gravity: roll, pitch and the
velocity come out together, as in VINS-Mono's or OpenVINS's dynamic
initialisation but with a metric laser instead of a monocular scale.  What a
short window cannot separate stays in the quality figures: the tilt and an
accelerometer bias along it (``accel_bias_sigma / g`` rad, their marginal σ
says so), and a match chain through featureless space (few accepted matches).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from itertools import pairwise

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X
from hybridnav.datasets.records import LaserScan
from hybridnav.stages.fuse.config import InitSettings, ScanMatchSettings
from hybridnav.stages.fuse.imu import ImuTimeline
from hybridnav.stages.fuse.scanmatch import (
    PlanarScan,
    ScanMatch,
    between_factor,
    match_scans,
    planar_scan,
)
from scipy.linalg import solve_triangular
from scipy.stats import chi2


@dataclass(frozen=True)
class EarlyScans:
    """The front end's laser over the first seconds, for an initialisation in motion."""

    scans: tuple[LaserScan, ...]
    T_B_L: np.ndarray


@dataclass(frozen=True)
class DynamicQuality:
    """How well the laser and IMU determined the initial state (no ground truth)."""

    scans: int
    matches_accepted: int
    tilt_sigma_deg: float
    """Largest marginal σ of roll and pitch at the first keyframe."""
    speed_sigma_m_s: float
    """Largest marginal σ of the first keyframe's horizontal velocity (a horizontal laser
    sees the vertical one only through its loose out-of-plane information)."""
    imu_chi2_per_dof: float
    """Whitened IMU residuals at the solution, per dimension (≈ 1 when consistent)."""
    laser_chi2_per_dof: float
    """Whitened scan-match residuals in the laser's plane, per dimension."""

    @property
    def match_share(self) -> float:
        return self.matches_accepted / max(self.scans - 1, 1)

    def problems(self, s: InitSettings) -> list[str]:
        """Why this solution is not good enough to start the graph from (empty: it is)."""
        out = []
        if self.match_share < s.dynamic_min_match_share:
            out.append(f"only {self.match_share:.0%} of the scan matches accepted")
        if self.tilt_sigma_deg > math.degrees(s.dynamic_max_tilt_sigma_rad):
            out.append(f"roll/pitch σ {self.tilt_sigma_deg:.2f}° too loose")
        if self.speed_sigma_m_s > s.dynamic_max_speed_sigma:
            out.append(f"velocity σ {self.speed_sigma_m_s:.2f} m/s too loose")
        worst = max(self.imu_chi2_per_dof, self.laser_chi2_per_dof)
        if worst > s.dynamic_max_chi2_per_dof:
            out.append(f"residuals {worst:.1f}× their noise (IMU and laser disagree)")
        return out


@dataclass(frozen=True)
class DynamicInit:
    """The first keyframe's state from the joint solve (world yaw: the gauge's)."""

    R_W_B: np.ndarray
    v_W: np.ndarray
    bias: gtsam.imuBias.ConstantBias
    tilt_sigma_rad: float
    velocity_covariance: np.ndarray
    """3×3 marginal covariance of ``v_W``."""
    quality: DynamicQuality


NODE_SPACING_S = 0.045
"""Scans used by the solve are at least this far apart (every second one at 40 Hz): half
the ICP runs and an eighth of the dense QR, the metric motion still seen every 50 ms."""

LONG_BASELINE = 10
"""Scans apart (0.5 s at the node spacing) of the direct matches beside the consecutive ones."""

LASER_REST_GAP = 4
"""Scans apart (100 ms at 40 Hz) of the pairs ``laser_moved`` matches: ICP's few millimetres
of noise stay below 0.1 m/s, a drive's tens of centimetres inside the correspondence gate."""

LASER_REST_SAMPLES = 5
"""Pairs of consecutive scans checked across a window by ``laser_moved``."""


def laser_moved(
    early: EarlyScans, t_a_ns: int, t_b_ns: int, settings: ScanMatchSettings, speed_m_s: float
) -> bool | None:
    """Whether the laser moved faster than ``speed_m_s`` anywhere in ``[t_a, t_b]``: ICP from
    rest between scans ``LASER_REST_GAP`` apart at ``LASER_REST_SAMPLES`` places (a refused
    match counts as moved); None without scans there.  An IMU cannot tell a steady straight
    drive from standstill; the laser can.  Scans close in time only: scans a second apart
    in a street match at a wrong place as readily as at the right one.  A pair moved when
    it is both faster than ``speed_m_s`` and significant against ICP's own covariance
    (``_significant``)."""
    times = np.array([s.t_ns for s in early.scans], dtype=np.int64)
    inside = np.flatnonzero((times >= t_a_ns) & (times <= t_b_ns))
    if inside.size <= LASER_REST_GAP:
        return None
    last = inside[-1] - LASER_REST_GAP
    picks = np.unique(np.linspace(inside[0], last, LASER_REST_SAMPLES).astype(int))
    for i in picks:
        j = i + LASER_REST_GAP
        target, source = (planar_scan(early.scans[k].points_L()) for k in (i, j))
        match = match_scans(target, source, np.eye(4), settings)
        if isinstance(match, str):
            return True
        dt = (times[j] - times[i]) * 1e-9
        fast = float(np.linalg.norm(match.T_t_s[:3, 3])) > speed_m_s * dt
        if fast and _significant(match):
            return True
    return False


REST_SIGNIFICANCE = 0.999
"""A scan pair's motion counts as motion only when ICP's own covariance puts it outside
this share of rest: along a street ICP slides centimetres between two scans of a
standing car (1–2.5 cm on the demo's street at rest, χ² ≤ 3.4; a drive's scans ≥ 2 400)."""


def _significant(match: ScanMatch) -> bool:
    """Whether ``match`` differs from no motion beyond its own uncertainty (χ², the
    directions a degenerate match dropped left out)."""
    xi = np.asarray(gtsam.Pose3.Logmap(gtsam.Pose3(match.T_t_s)))
    d2 = float(xi @ np.linalg.solve(match.covariance, xi))
    return d2 > float(chi2.ppf(REST_SIGNIFICANCE, 6 - match.dropped.shape[0]))


def _node_time(scan: LaserScan) -> int:
    times = scan.beam_times_ns
    return int(times[0] + (times[-1] - times[0]) // 2)


def _consecutive(planar: list[PlanarScan], settings: ScanMatchSettings) -> list[ScanMatch | None]:
    """ICP of each scan onto the one before (None where refused), each started from the
    last accepted motion (the first from rest)."""
    guess, out = np.eye(4), []
    for prev, cur in pairwise(planar):
        match = match_scans(prev, cur, guess, settings)
        if isinstance(match, str):
            out.append(None)
            continue
        guess = match.T_t_s
        out.append(match)
    return out


def _long_baselines(
    planar: list[PlanarScan], chain: list[ScanMatch | None], settings: ScanMatchSettings
) -> dict[tuple[int, int], ScanMatch]:
    """Matches of scan i onto scan i − ``LONG_BASELINE`` (from the chain between them, where
    it is unbroken): a chain's errors add up, a direct match's do not, and the acceleration
    the tilt is read from is a second difference of these positions."""
    out = {}
    for j in range(LONG_BASELINE, len(planar)):
        links = chain[j - LONG_BASELINE : j]
        if any(m is None for m in links):
            continue
        guess = np.eye(4)
        for m in links:
            guess = guess @ m.T_t_s
        match = match_scans(planar[j - LONG_BASELINE], planar[j], guess, settings, False)
        if not isinstance(match, str):
            out[(j - LONG_BASELINE, j)] = match
    return out


def dynamic_initialisation(
    timeline: ImuTimeline,
    params: gtsam.PreintegrationCombinedParams,
    t0_ns: int,
    R_guess: np.ndarray,
    early: EarlyScans,
    settings: InitSettings,
    scan_settings: ScanMatchSettings,
) -> DynamicInit | str:
    """Solve the first keyframe's attitude, velocity and bias; or say why it cannot be."""
    end = t0_ns + round(settings.dynamic_window_s * 1e9)
    scans: list[LaserScan] = []
    for scan in early.scans:
        t = _node_time(scan)
        if t0_ns < t <= min(end, timeline.end_ns) and (
            not scans or t - _node_time(scans[-1]) >= NODE_SPACING_S * 1e9
        ):
            scans.append(scan)
    if len(scans) < 3:
        return f"{len(scans)} laser scans in the first {settings.dynamic_window_s:g} s"
    planar = [planar_scan(s.points_L()) for s in scans]
    matches = _consecutive(planar, scan_settings)
    accepted = sum(m is not None for m in matches)
    long = _long_baselines(planar, matches, scan_settings)
    if accepted < 2:
        return f"{accepted} of {len(matches)} scan matches accepted"
    times = [t0_ns] + [_node_time(s) for s in scans]
    T_B_L, T_L_B = early.T_B_L, np.linalg.inv(early.T_B_L)
    graph, values = gtsam.NonlinearFactorGraph(), gtsam.Values()
    tilt = settings.tilt_sigma_moving_rad
    pose_sigmas = np.array([tilt, tilt, settings.yaw_sigma_rad] + [settings.position_sigma_m] * 3)
    pose0 = gtsam.Pose3(gtsam.Rot3(R_guess), np.zeros(3))
    graph.add(
        gtsam.PriorFactorPose3(
            X(0), pose0, gtsam.noiseModel.Diagonal.Sigmas(_body_sigmas(R_guess, pose_sigmas))
        )
    )
    graph.add(
        gtsam.PriorFactorConstantBias(
            B(0),
            gtsam.imuBias.ConstantBias(),
            gtsam.noiseModel.Diagonal.Sigmas(
                np.array([settings.accel_bias_sigma] * 3 + [settings.gyro_bias_sigma] * 3)
            ),
        )
    )
    # Initial guess: node 1 (the first scan, within a scan period of t0) at the first
    # keyframe's pose, the others chained from the matches (constant velocity across a
    # refusal); velocities from central differences.
    T_W_B, step = [pose0.matrix(), pose0.matrix()], np.eye(4)
    for m in matches:
        step = T_B_L @ m.T_t_s @ T_L_B if m is not None else step
        T_W_B.append(T_W_B[-1] @ step)
    values.insert(B(0), gtsam.imuBias.ConstantBias())
    for i, T in enumerate(T_W_B):
        a, b = (1, 2) if i <= 1 else (i - 1, min(i + 1, len(times) - 1))
        values.insert(X(i), gtsam.Pose3(T))
        values.insert(V(i), (T_W_B[b][:3, 3] - T_W_B[a][:3, 3]) / ((times[b] - times[a]) * 1e-9))
    for i in range(1, len(times)):
        pim = gtsam.PreintegratedImuMeasurements(params, gtsam.imuBias.ConstantBias())
        timeline.integrate(pim, timeline.span(times[i - 1], times[i]))
        graph.add(gtsam.ImuFactor(X(i - 1), V(i - 1), X(i), V(i), B(0), pim))
    laser = gtsam.NonlinearFactorGraph()
    for i, m in enumerate(matches):
        if m is not None:
            laser.add(between_factor(m, X(i + 1), X(i + 2), T_B_L, T_B_L, scan_settings.huber_k))
    for (a, b), m in long.items():
        laser.add(between_factor(m, X(a + 1), X(b + 1), T_B_L, T_B_L, scan_settings.huber_k))
    graph.push_back(laser)
    try:
        lm = gtsam.LevenbergMarquardtParams()
        lm.setMaxIterations(100)
        lm.setLinearSolverType("MULTIFRONTAL_QR")  # bias information ~1e9 beside poses
        result = gtsam.LevenbergMarquardtOptimizer(graph, values, lm).optimize()
    except RuntimeError as exc:
        return f"the joint solve failed ({exc})"
    P = _first_marginal(graph, result)
    if P is None:
        return "the joint solve left the first state undetermined"
    P_pose, P_vel = P[:6, :6], P[6:9, 6:9]
    R = result.atPose3(X(0)).rotation().matrix()
    tilt_sigma = _tilt_sigma(R, P_pose[:3, :3])
    speed_sigma = float(np.sqrt(np.linalg.eigvalsh(P_vel[:2, :2]).max()))
    quality = DynamicQuality(
        scans=len(scans),
        matches_accepted=accepted,
        tilt_sigma_deg=math.degrees(tilt_sigma),
        speed_sigma_m_s=speed_sigma,
        imu_chi2_per_dof=_chi2_per_dof(graph, result, "imu"),
        laser_chi2_per_dof=_chi2_per_dof(laser, result, "laser"),
    )
    return DynamicInit(
        R_W_B=R,
        v_W=np.asarray(result.atVector(V(0))),
        bias=result.atConstantBias(B(0)),
        tilt_sigma_rad=tilt_sigma,
        velocity_covariance=P_vel,
        quality=quality,
    )


def _first_marginal(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values) -> np.ndarray | None:
    """Marginal covariance of ``X(0), V(0)`` (9×9), eliminating the rest by QR: GTSAM's
    ``Marginals`` factorises by Cholesky, which a scan-rate IMU chain (velocity information
    ~1e6 beside σ-1 laser directions) declares indeterminate."""
    ordering = gtsam.Ordering()
    ordering.push_back(X(0))
    ordering.push_back(V(0))
    try:
        bayes = graph.linearize(values).marginalMultifrontalBayesNet(ordering, gtsam.EliminateQR)
    except RuntimeError:
        return None
    R, _ = bayes.matrix()
    d = np.abs(np.diag(R))
    if d.size != 9 or d.min() < 1e-12 * d.max():
        return None
    R_inv = solve_triangular(R, np.eye(9))
    return R_inv @ R_inv.T


def _body_sigmas(R_W_B: np.ndarray, world_sigmas: np.ndarray) -> np.ndarray:
    """Per-axis σ of a prior stated about world axes (tilt, yaw) as a body-frame diagonal:
    exact for a level body, and the tilts here are a few degrees."""
    rot = np.abs(R_W_B.T) @ world_sigmas[:3]
    return np.concatenate([rot, world_sigmas[3:]])


def _tilt_sigma(R_W_B: np.ndarray, P_rot_body: np.ndarray) -> float:
    """Largest σ of the rotation about the world's horizontal axes (roll and pitch)."""
    P_W = R_W_B @ P_rot_body @ R_W_B.T
    return float(np.sqrt(np.linalg.eigvalsh(P_W[:2, :2]).max()))


def _chi2_per_dof(graph: gtsam.NonlinearFactorGraph, values: gtsam.Values, kind: str) -> float:
    """Twice the factors' error over their informative dimensions (IMU: 9 each; a planar
    scan match: 3)."""
    total, dims = 0.0, 0
    for i in range(graph.size()):
        f = graph.at(i)
        if kind == "imu" and isinstance(f, gtsam.ImuFactor):
            total, dims = total + 2.0 * f.error(values), dims + 9
        elif kind == "laser" and isinstance(f, gtsam.BetweenFactorPose3):
            total, dims = total + 2.0 * f.error(values), dims + 3
    return total / max(dims, 1)

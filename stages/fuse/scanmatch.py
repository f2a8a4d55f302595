"""Scan-to-scan matching of 2D laser scans with open3d ICP, and its between-pose factor.

A scan is matched in its *level frame* (``level_frame``): at the laser, z up
by the body's estimated attitude, its points projected on the horizontal, as
Cartographer does with 2D range data.  A laser mounted a little tilted sweeps
a tilted plane, and between two keyframes that plane also moves along its own
normal; where it cuts a vertical wall, the cut then slides sideways in the
plane, which ICP in the laser's own plane reads as sideways motion (demo
session, laser tilted 2°: +1.3 mm across the street per 2.4 m step, every step
the same sign, matched from the truth; levelled: −0.1 mm).  Projected on the
horizontal, the cut of a vertical wall is its footprint, wherever the plane
cuts it.

open3d's point-to-plane ICP works on these planar points unchanged when the
target's normals are given in the plane (estimated here from neighbouring
beams, because open3d's 3D normal estimation on coplanar points returns the
plane's own normal) and the points are put exactly on z = 0: the roll, pitch
and height rows of the normal equations are then exactly zero, and Eigen's
LDLT leaves them at the initial guess (made planar too).  A second ICP from
the least-squares match weights the residuals by a Cauchy kernel
(``robust_kernel_m``: pairs on different surfaces otherwise bias a match along
the street at speed; least squares first for its wider basin, except from a chain of
matches already refined, to an older keyframe's scan).  The
information matrix is
the Gauss–Newton Hessian of the weighted point-to-plane residuals at the
solution (open3d's own IRLS weights, 1 / (1 + (r/k)²)), scaled by their
weighted variance and by ``yaw_information_scale`` / ``information_scale``
(neighbouring residuals are correlated), with a floor
(``min_sigma_m``, ``min_sigma_rad``) for what the Hessian cannot know
(sampling: the two scans never hit the same points); the three directions a
planar scan cannot see get ``out_of_plane_sigma``.  It is
computed for a left perturbation in the target's level frame and moved to the
right perturbation of the body-frame relative pose that ``BetweenFactorPose3``
uses, with the adjoints of the ICP result and of the source's ``T_B_F``.

Degenerate matches (``well_conditioned``: a tunnel's axis, a street ICP cannot read
along) get no information along what the scan cannot see, and keep the prediction
there (docs/fusion-degeneracy.md).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import gtsam
import numpy as np
import open3d as o3d
from hybridnav.datasets.geometry import invert_T
from hybridnav.stages.fuse.config import ScanMatchSettings
from scipy.spatial import cKDTree

NORMAL_NEIGHBOURS = 2
"""Beams on each side used to estimate a point's in-plane normal."""
MAX_NEIGHBOUR_GAP_M = 0.3
PLANAR = np.array([2, 3, 4])
"""Tangent indices (rotation z, translation x, y) a horizontal scan observes."""
DEGENERATE_SIGMA = 1e3
"""Sigma (m, rad) standing for "no information" where a covariance must be finite."""
MAX_LEVEL_TILT_DEG = 45.0
"""A laser whose plane is tilted more than this is matched in its own plane: levelling
would squash the scan."""


def level_frame(R_W_L: np.ndarray) -> np.ndarray:
    """``T_L_F``: the laser's level frame F (at the laser, z up, x its x axis on the
    horizontal), or the laser's own frame when its plane is tilted more than
    ``MAX_LEVEL_TILT_DEG``.  A scan's points in F are ``points_L @ T_L_F[:3, :3]``."""
    T_L_F = np.eye(4)
    if abs(R_W_L[2, 2]) < np.cos(np.radians(MAX_LEVEL_TILT_DEG)):
        return T_L_F
    yaw = float(np.arctan2(R_W_L[1, 0], R_W_L[0, 0]))
    c, s = np.cos(yaw), np.sin(yaw)
    T_L_F[:3, :3] = R_W_L.T @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    return T_L_F


@dataclass(frozen=True)
class ScanMatch:
    """An accepted ICP result: ``T_target_source`` and its information (left, target frame).

    A degenerate match's information is singular (rank 6 − ``dropped``): ``covariance``
    then gives the dropped directions ``DEGENERATE_SIGMA`` instead of infinity, for the
    prediction gate and the chain of matches."""

    T_t_s: np.ndarray
    information: np.ndarray
    fitness: float
    rmse_m: float
    points: int
    covariance: np.ndarray
    dropped: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """(d, 3) the in-plane directions given no information, unit vectors in (yaw·lever,
    x, y) of the target's level frame."""

    @property
    def degenerate(self) -> bool:
        return self.dropped.shape[0] > 0


@dataclass(frozen=True)
class KeyframeMatch:
    """A scan match between two keyframes as the diagnostics read it: keyframes ``target``
    and ``source``, the measured ``T_L_target_L_source`` in the laser frame (the factor's
    body-frame measurement moved through ``T_B_L``), and ICP's fitness and RMSE."""

    target: int
    source: int
    T_L: np.ndarray
    fitness: float
    rmse_m: float
    dropped: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))
    """The match's degenerate directions (``ScanMatch.dropped``)."""

    def residual_L(self, poses: np.ndarray, T_B_L: np.ndarray) -> np.ndarray:
        """``T_L⁻¹ · T_opt``: the measured motion against the relative pose of the solved
        body poses ``poses``, in the laser frame (the diagnostics' and trust checks' residual)."""
        T_opt_L = invert_T(T_B_L) @ np.linalg.solve(poses[self.target], poses[self.source]) @ T_B_L
        return np.linalg.solve(self.T_L, T_opt_L)


def normals_2d(points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """In-plane unit normals from neighbouring beams, and a mask of points where that works."""
    n = points.shape[0]
    idx = np.clip(
        np.arange(n)[:, None] + np.arange(-NORMAL_NEIGHBOURS, NORMAL_NEIGHBOURS + 1), 0, n - 1
    )
    nb = points[idx][:, :, :2]
    spread = np.linalg.norm(nb - points[:, None, :2], axis=2).max(axis=1)
    c = nb - nb.mean(axis=1, keepdims=True)
    w, v = np.linalg.eigh(np.einsum("nki,nkj->nij", c, c))
    normals = np.column_stack([v[:, :, 0], np.zeros(n)])
    ok = (spread < MAX_NEIGHBOUR_GAP_M) & (w[:, 0] < 0.1 * np.maximum(w[:, 1], 1e-12))
    return normals, ok


def planar(T: np.ndarray) -> np.ndarray:
    """The in-plane part of a transform: its yaw about z and its x, y translation."""
    yaw = float(np.arctan2(T[1, 0], T[0, 0]))
    c, s = np.cos(yaw), np.sin(yaw)
    out = np.eye(4)
    out[:2, :2] = [[c, -s], [s, c]]
    out[:2, 3] = T[:2, 3]
    return out


def _cloud(points: np.ndarray, normals: np.ndarray | None = None) -> o3d.geometry.PointCloud:
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points))
    if normals is not None:
        cloud.normals = o3d.utility.Vector3dVector(normals)
    return cloud


@dataclass(frozen=True)
class PlanarScan:
    """A scan ready for matching: its points on surfaces, exactly in z = 0, with normals.

    Made once per keyframe (it is the source of one match and the target of the next).
    Only points on surfaces are kept, in both roles: a corner or an isolated return in
    the source has no counterpart to slide onto and biases the match (centimetres at
    standstill).  Exactly planar: a point's height in the level frame would otherwise
    give the roll/pitch rows pivots, and LDLT would divide by them.
    """

    points: np.ndarray
    normals: np.ndarray
    raw_points: int


def planar_scan(points: np.ndarray) -> PlanarScan:
    """The surface points of a de-skewed scan (in its level frame) with their normals."""
    flat = points * [1.0, 1.0, 0.0]
    if flat.shape[0] < 2 * NORMAL_NEIGHBOURS + 1:
        return PlanarScan(np.zeros((0, 3)), np.zeros((0, 3)), int(flat.shape[0]))
    normals, ok = normals_2d(flat)
    return PlanarScan(flat[ok], normals[ok], int(flat.shape[0]))


def _icp(
    source: o3d.geometry.PointCloud,
    target: o3d.geometry.PointCloud,
    distance: float,
    init: np.ndarray,
    iterations: int,
    kernel_m: float | None,
) -> o3d.pipelines.registration.RegistrationResult:
    """Point-to-plane ICP on one thread: open3d's parallel sums change in the last bits from
    run to run, and the stage promises byte-identical outputs."""
    threads = o3d.utility.get_max_threads()
    o3d.utility.set_max_threads(1)
    try:
        return o3d.pipelines.registration.registration_icp(
            source,
            target,
            distance,
            init,
            o3d.pipelines.registration.TransformationEstimationPointToPlane(
                o3d.pipelines.registration.L2Loss()
                if kernel_m is None
                else o3d.pipelines.registration.CauchyLoss(kernel_m)
            ),
            o3d.pipelines.registration.ICPConvergenceCriteria(max_iteration=iterations),
        )
    finally:
        o3d.utility.set_max_threads(threads)


def match_scans(
    target: PlanarScan,
    source: PlanarScan,
    init: np.ndarray,
    settings: ScanMatchSettings,
    least_squares_first: bool = True,
) -> ScanMatch | str:
    """ICP of ``source`` onto ``target`` from ``init``; the match, or why it was refused.

    ``least_squares_first=False`` is for an ``init`` made of refined matches (the chain
    to an older keyframe's scan): its basin is not needed there, and the Cauchy ICP runs
    alone at the finest gate (19 simulated sessions: the same accuracy, docs/decisions/015-*)."""
    if min(target.raw_points, source.raw_points) < settings.min_points:
        return "too few laser points"
    if min(target.points.shape[0], source.points.shape[0]) < settings.min_points:
        return "too few surfaces with a normal"
    init = planar(init)
    kernel_m = settings.robust_kernel_m
    source_cloud, target_cloud = _cloud(source.points), _cloud(target.points, target.normals)
    iterations = settings.max_iterations
    refusal = "ICP fitness {:.2f} below " + f"{settings.min_fitness:g}"
    if least_squares_first or kernel_m is None:
        for distance in settings.max_correspondence_m:
            result = _icp(source_cloud, target_cloud, distance, init, iterations, None)
            if result.fitness >= settings.min_fitness:
                break
        else:
            return refusal.format(result.fitness)
        if kernel_m is not None:
            T = np.asarray(result.transformation)
            result = _icp(source_cloud, target_cloud, distance, T, iterations, kernel_m)
    else:
        distance = settings.max_correspondence_m[0]
        result = _icp(source_cloud, target_cloud, distance, init, iterations, kernel_m)
        if result.fitness < settings.min_fitness:
            return refusal.format(result.fitness)
    corr = np.asarray(result.correspondence_set)
    T = np.asarray(result.transformation)
    p = source.points[corr[:, 0]] @ T[:3, :3].T + T[:3, 3]
    q, n = target.points[corr[:, 1]], target.normals[corr[:, 1]]
    r = np.einsum("ni,ni->n", p - q, n)
    J = np.hstack([np.cross(p, n), n])
    w = np.ones_like(r) if kernel_m is None else 1.0 / (1.0 + (r / kernel_m) ** 2)
    dof = max(float(w.sum()) - 3, 1.0)
    variance = max(float(w @ r**2) / dof, 1e-6)
    scale = np.sqrt([settings.yaw_information_scale] + [settings.information_scale] * 2)
    H = ((J * w[:, None]).T @ J)[np.ix_(PLANAR, PLANAR)] / variance * np.outer(scale, scale)
    floor = np.diag([settings.min_sigma_rad**2, settings.min_sigma_m**2, settings.min_sigma_m**2])
    rmse = float(np.sqrt(np.mean(r**2)))
    probe = _Probe(target, source.points, T, distance, variance)
    kept = well_conditioned(H, probe, settings)
    info = np.eye(6) / settings.out_of_plane_sigma**2
    if kept is None:
        cov = np.linalg.inv(H)
        cov += floor
        info[np.ix_(PLANAR, PLANAR)] = np.linalg.inv(cov)
        return ScanMatch(T, info, float(result.fitness), rmse, len(corr), np.linalg.inv(info))
    basis, values, dropped = kept
    # Information on the kept subspace only, with the floor's covariance added there:
    # B (Λ⁻¹ + B⁺ F B⁺ᵀ)⁻¹ Bᵀ, B the kept eigenvectors in parameter units (B⁺ B = I).
    pinv = np.linalg.pinv(basis)
    inner = np.diag(1.0 / values) + pinv @ floor @ pinv.T
    info[np.ix_(PLANAR, PLANAR)] = basis @ np.linalg.inv(inner) @ basis.T
    cov = np.linalg.pinv(info[np.ix_(PLANAR, PLANAR)])
    for u in dropped:
        cov += DEGENERATE_SIGMA**2 * _dominant(u)
    covariance = np.eye(6) * settings.out_of_plane_sigma**2
    covariance[np.ix_(PLANAR, PLANAR)] = cov
    T = _remap(T, init, dropped, settings.degeneracy_lever_m)
    return ScanMatch(T, info, float(result.fitness), rmse, len(corr), covariance, dropped)


class _Probe:
    """The match's cost with correspondences found anew after moving the source: what the
    scans really say about a direction, where the normal equations may only echo the
    noise of the estimated normals."""

    def __init__(
        self, target: PlanarScan, source: np.ndarray, T: np.ndarray, gate_m: float, var: float
    ) -> None:
        self.tree = cKDTree(target.points[:, :2])
        self.target, self.source, self.T = target, source, T
        self.gate, self.variance = gate_m, var
        self.base = self.cost(np.eye(4))

    def cost(self, step: np.ndarray) -> float:
        """Sum of squared point-to-plane residuals (each at most the gate) after ``step``."""
        T = step @ self.T
        p = self.source @ T[:3, :3].T + T[:3, 3]
        _, j = self.tree.query(p[:, :2])
        r = np.einsum("ni,ni->n", p - self.target.points[j], self.target.normals[j])
        return float(np.minimum(r * r, self.gate**2).sum())

    def information(self, direction: np.ndarray, lever: float, step_m: float) -> float:
        """Information along a unit metric direction (yaw·lever, x, y): the cost's mean rise
        for steps of ±``step_m`` over ``step_m²/2``, in units of the residuals' variance."""
        rise = 0.0
        for sign in (1.0, -1.0):
            yaw, x, y = sign * step_m * direction
            c, s = np.cos(yaw / lever), np.sin(yaw / lever)
            step = np.eye(4)
            step[:2, :2] = [[c, -s], [s, c]]
            step[:2, 3] = x, y
            rise += 0.5 * (self.cost(step) - self.base)
        return 2.0 * rise / (step_m**2 * self.variance)


def well_conditioned(
    H: np.ndarray, probe: _Probe, settings: ScanMatchSettings
) -> tuple[np.ndarray, np.ndarray, np.ndarray] | None:
    """The degeneracy analysis of a match's in-plane information ``H`` (yaw, x, y).

    Its eigen-decomposition in metric units (yaw times ``degeneracy_lever_m``): a
    direction is degenerate when its eigenvalue is below ``degenerate_ratio`` of the
    largest *and* re-matching the scans moved ``degeneracy_probe_m`` along it raises
    the cost by less than that ratio of the largest direction's information would
    (``_Probe``).  The probe tells a tunnel's axis, whose little information in the
    normal equations is the noise of the normals estimated on walls parallel to it
    (0.7 % of the lateral information on a simulated tunnel, as much as a street with
    set-back facades), from a street's, where the moved scan lands on other surfaces.
    Returns None when every direction is well conditioned, else the kept directions in
    parameter units (3, r) with their eigenvalues (r,), and the dropped unit directions
    in metric units (3 − r, 3).
    """
    if settings.degenerate_ratio is None:
        return None
    lever = settings.degeneracy_lever_m
    D = np.diag([1.0 / lever, 1.0, 1.0])
    values, vectors = np.linalg.eigh(D @ H @ D)
    weak = values < settings.degenerate_ratio * values[-1]
    if not weak.any():
        return None
    best = probe.information(vectors[:, -1], lever, settings.degeneracy_probe_m)
    for i in np.flatnonzero(weak):
        seen = probe.information(vectors[:, i], lever, settings.degeneracy_probe_m)
        weak[i] = seen < settings.degenerate_ratio * best
    if not weak.any():
        return None
    return np.linalg.inv(D) @ vectors[:, ~weak], values[~weak], vectors[:, weak].T


def _dominant(u: np.ndarray) -> np.ndarray:
    """The projector onto a dropped direction's dominant part, translation (0, x, y) or yaw:
    the σ standing for "none" must not leak through the other part's small share."""
    if abs(u[0]) > np.hypot(u[1], u[2]):
        return np.diag([1.0, 0.0, 0.0])
    t = np.array([0.0, u[1], u[2]]) / np.hypot(u[1], u[2])
    return np.outer(t, t)


def _remap(T: np.ndarray, init: np.ndarray, dropped: np.ndarray, lever: float) -> np.ndarray:
    """ICP's result with its correction of ``init`` along the dropped directions undone:
    along them the normal equations are noise, and the prediction stands (solution
    remapping).  Corrections are left perturbations (yaw·lever, x, y)."""
    D = T @ invert_T(init)
    delta = np.array([lever * np.arctan2(D[1, 0], D[0, 0]), D[0, 3], D[1, 3]])
    for u in dropped:
        delta -= (u @ delta) * u
    c, s = np.cos(delta[0] / lever), np.sin(delta[0] / lever)
    step = np.eye(4)
    step[:2, :2] = [[c, -s], [s, c]]
    step[:2, 3] = delta[1:]
    return planar(step @ init)


def prediction_chi2(match: ScanMatch, init: np.ndarray, cov_prediction: np.ndarray) -> float:
    """Squared Mahalanobis distance of ICP's horizontal correction of ``init`` (the
    predicted ``T_target_source``), with ICP's covariance plus ``cov_prediction`` (2×2,
    the prediction's x, y covariance in the target's level frame)."""
    d = match.T_t_s[:2, 3] - init[:2, 3]
    cov = match.covariance[3:5, 3:5] + cov_prediction
    return float(d @ np.linalg.solve(cov, d))


def between_factor(
    match: ScanMatch,
    key_a: int,
    key_b: int,
    T_B_Fa: np.ndarray,
    T_B_Fb: np.ndarray,
    huber_k: float,
) -> gtsam.BetweenFactorPose3:
    """Between factor on body poses a (target scan) → b (source scan); ``T_B_Fa``,
    ``T_B_Fb``: where each scan's matching frame was on the body."""
    T_ab = T_B_Fa @ match.T_t_s @ invert_T(T_B_Fb)
    A = gtsam.Pose3(T_B_Fb).AdjointMap() @ gtsam.Pose3(match.T_t_s).inverse().AdjointMap()
    if match.degenerate:
        gaussian = _singular_gaussian(match.information, A)
    else:
        cov_left = np.linalg.inv(match.information)
        cov = A @ cov_left @ A.T
        cov = 0.5 * (cov + cov.T)
        gaussian = gtsam.noiseModel.Gaussian.Covariance(cov)
    noise = gtsam.noiseModel.Robust.Create(
        gtsam.noiseModel.mEstimator.Huber.Create(huber_k), gaussian
    )
    return gtsam.BetweenFactorPose3(key_a, key_b, gtsam.Pose3(T_ab), noise)


def _singular_gaussian(info_left: np.ndarray, A: np.ndarray) -> gtsam.noiseModel.Gaussian:
    """The noise model of a degenerate match: information ``A⁻ᵀ Λ A⁻¹`` moved to the factor's
    tangent, as a square-root information with zero rows for the dropped directions (no
    information at all, rather than a large finite sigma)."""
    A_inv = np.linalg.inv(A)
    info = A_inv.T @ info_left @ A_inv
    values, vectors = np.linalg.eigh(0.5 * (info + info.T))
    R = np.sqrt(np.clip(values, 0.0, None))[:, None] * vectors.T
    return gtsam.noiseModel.Gaussian.SqrtInformation(R, False)

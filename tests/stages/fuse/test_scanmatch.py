"""Scan-to-scan ICP on scenes ray-cast with open3d: accuracy, the gate schedule, refusals,
matching a tilted laser's scans in their level frames, and the between factor's noise."""

from __future__ import annotations

import gtsam
import numpy as np
import open3d as o3d
import pytest
from hybridnav.datasets.geometry import invert_T
from hybridnav.stages.fuse.config import ScanMatchSettings
from hybridnav.stages.fuse.scanmatch import (
    ScanMatch,
    between_factor,
    level_frame,
    match_scans,
    planar_scan,
    prediction_chi2,
)
from scipy.spatial.transform import Rotation

SIGMA = 0.01
MOTION = (2.5, 0.04, 0.01)
"""Laser motion between the two scans: x, y (m), yaw (rad): 0.5 s at 5 m/s."""


def _street(seed: int) -> o3d.t.geometry.RaycastingScene:
    """Façades 6 m either side of a 60 m street, each building set back by its own few
    decimetres (so the street's length is observable), and a few posts on the kerb."""
    rng = np.random.default_rng(seed)
    mesh = o3d.geometry.TriangleMesh()
    for side in (-1.0, 1.0):
        x = -30.0
        while x < 30.0:
            width = rng.uniform(4.0, 9.0)
            setback = rng.uniform(0.0, 0.6)
            box = o3d.geometry.TriangleMesh.create_box(width, 3.0, 10.0)
            y0 = 6.0 + setback if side > 0 else -9.0 - setback
            mesh += box.translate((x, y0, -5.0))
            x += width
        for px in rng.uniform(-25.0, 25.0, 4):
            mesh += o3d.geometry.TriangleMesh.create_box(0.2, 0.2, 10.0).translate(
                (px, side * 4.0 - 0.1, -5.0)
            )
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return scene


def _points(
    scene: o3d.t.geometry.RaycastingScene, T_W_L: np.ndarray, seed: int, sigma: float = SIGMA
) -> np.ndarray:
    """A 270° 1081-beam scan (UTM-30LX-like) from the laser pose ``T_W_L``, in its frame."""
    rng = np.random.default_rng(seed)
    angles = np.linspace(-0.75 * np.pi, 0.75 * np.pi, 1081)
    d_L = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
    d_W = d_L @ T_W_L[:3, :3].T
    rays = np.hstack([np.tile(T_W_L[:3, 3], (len(angles), 1)), d_W]).astype(np.float32)
    r = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(float)
    keep = r < 30.0
    r = r[keep] + rng.normal(scale=sigma, size=keep.sum())
    return d_L[keep] * r[:, None]


def _scan(scene: o3d.t.geometry.RaycastingScene, x: float, y: float, yaw: float, seed: int):
    """A level laser's scan from (x, y, yaw)."""
    return planar_scan(_points(scene, _planar_T(x, y, yaw), seed))


def _planar_T(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = x, y
    return T


def _error(T_est: np.ndarray, true: np.ndarray | None = None) -> tuple[float, float, float]:
    """Along-street, across-street (m) and yaw (rad) error of a match against ``true``
    (by default ``MOTION``)."""
    E = np.linalg.inv(_planar_T(*MOTION) if true is None else true) @ T_est
    return float(E[0, 3]), float(E[1, 3]), float(np.arctan2(E[1, 0], E[0, 0]))


@pytest.fixture(scope="module")
def street_scans():
    scene = _street(seed=3)
    return _scan(scene, 0.0, 0.0, 0.0, seed=1), _scan(scene, *MOTION, seed=2)


@pytest.mark.parametrize("offset", [(0.01, -0.005, 0.001), (-0.02, 0.01, -0.002)])
def test_match_from_a_good_prediction_is_millimetre_accurate(street_scans, offset):
    """A prediction a centimetre off (what the IMU gives over 0.5 s) is corrected to a few
    millimetres in both directions, and the claimed σ covers the remaining error."""
    target, source = street_scans
    init = _planar_T(MOTION[0] + offset[0], MOTION[1] + offset[1], MOTION[2] + offset[2])
    match = match_scans(target, source, init, ScanMatchSettings())
    assert not isinstance(match, str), match
    along, across, yaw = _error(match.T_t_s)
    sigma = np.sqrt(np.diag(np.linalg.inv(match.information))[[3, 4, 2]])
    assert abs(along) < 0.01 and abs(across) < 0.005 and abs(yaw) < 1e-3, (along, across, yaw)
    assert np.all(np.abs([along, across, yaw]) < 3.0 * sigma), (along, across, yaw, sigma)


def test_from_a_refined_chain_the_cauchy_icp_alone_is_as_accurate():
    """An older scan's match starts from the chain of refined matches, millimetres off;
    least squares' basin is not needed there.  Over twelve noisy streets at 5 and 10 m
    the Cauchy ICP alone (``least_squares_first=False``, half the cost) is within 25 % of
    least squares then Cauchy, along the street and in yaw (26 against 29 mm and 0.12
    against 0.11 mrad RMS at 5 m; 67 against 68 mm and 0.26 against 0.29 at 10 m)."""
    rng = np.random.default_rng(11)
    for step in (5.0, 10.0):
        true = _planar_T(step, 0.04, 0.01)
        errors: dict[bool, list[tuple[float, float]]] = {True: [], False: []}
        for seed in range(12):
            scene = _street(seed)
            target = planar_scan(_points(scene, np.eye(4), 2 * seed))
            source = planar_scan(_points(scene, true, 2 * seed + 1))
            init = true @ _planar_T(*(rng.normal(size=3) * [0.005, 0.002, 1e-4]))
            for first, found in errors.items():
                match = match_scans(target, source, init, ScanMatchSettings(), first)
                assert not isinstance(match, str), match
                along, _, yaw = _error(match.T_t_s, true)
                found.append((along, yaw))
        rms = {k: np.sqrt(np.mean(np.square(v), axis=0)) for k, v in errors.items()}
        assert np.all(rms[False] < 1.25 * rms[True]), (step, rms)


def test_robust_kernel_removes_the_pull_of_pairs_on_different_surfaces():
    """Noise-free scans 5 m apart (0.5 s at 10 m/s), matched from the true motion: in least
    squares the pairs on different surfaces (a setback's side seen from one scan only, a
    post's far face) pull the match along the street and in yaw, by 11 mm and 0.08 mrad
    RMS over these streets; with the default Cauchy kernel 4 mm and 0.003 mrad."""
    motion = (5.0, 0.04, 0.01)
    true = _planar_T(*motion)
    errors: dict[float | None, list[tuple[float, float]]] = {None: [], 0.01: []}
    for seed in range(6):
        scene = _street(seed)
        target = planar_scan(_points(scene, np.eye(4), 2 * seed, sigma=0.0))
        source = planar_scan(_points(scene, true, 2 * seed + 1, sigma=0.0))
        for kernel, found in errors.items():
            match = match_scans(target, source, true, ScanMatchSettings(robust_kernel_m=kernel))
            assert not isinstance(match, str), match
            along, _, yaw = _error(match.T_t_s, true)
            found.append((along, yaw))
    rms = {k: np.sqrt(np.mean(np.square(v), axis=0)) for k, v in errors.items()}
    assert ScanMatchSettings().robust_kernel_m == 0.01
    assert rms[None][0] > 0.006 and rms[None][1] > 3e-5, rms
    assert rms[0.01][0] < 0.5 * rms[None][0] and rms[0.01][1] < 0.2 * rms[None][1], rms


@pytest.mark.parametrize("step", [0.0, 5.0])
def test_claimed_yaw_sigma_is_honest_to_within_a_factor_of_two(step):
    """Over twelve streets with 1 cm range noise, from a prediction 1 cm and 0.2 mrad off,
    the yaw σ the matches claim is 1–2.2× their RMS yaw error (1.5× at rest, 1.8× at 5 m).
    With the Hessian's yaw scaled by 0.1 and a 0.3 mrad floor (before) they claimed 3–4×,
    and the gyro, claiming its share honestly, set the heading instead of the laser."""
    motion = (step, 0.04 if step else 0.0, 0.01 if step else 0.0)
    true = _planar_T(*motion)
    init = _planar_T(motion[0] + 0.01, motion[1] - 0.005, motion[2] + 2e-4)
    found, claimed = [], []
    for seed in range(12):
        scene = _street(seed)
        target = planar_scan(_points(scene, np.eye(4), 2 * seed))
        source = planar_scan(_points(scene, true, 2 * seed + 1))
        match = match_scans(target, source, init, ScanMatchSettings())
        assert not isinstance(match, str), match
        found.append(_error(match.T_t_s, true)[2])
        claimed.append(np.sqrt(match.covariance[2, 2]))
    ratio = np.sqrt(np.mean(np.square(claimed)) / np.mean(np.square(found)))
    assert 1.0 < ratio < 2.2, ratio


def test_matches_across_a_chain_stop_its_random_walk_at_a_stop():
    """Six noisy scans from one place on each of twelve streets (a vehicle at a stop),
    each ICP started a centimetre off: the chain of consecutive matches walks along the
    street (8.6 mm RMS at the sixth pose), and with each scan also matched to up to three
    older ones, as the front end does (``older_keyframes``), the graph holds it to 3.2."""
    settings = ScanMatchSettings()
    rng = np.random.default_rng(7)
    errors: dict[str, list[float]] = {"chain": [], "with older": []}
    for seed in range(12):
        scene = _street(seed)
        scans = [planar_scan(_points(scene, np.eye(4), 100 * seed + i)) for i in range(6)]
        graphs = {name: gtsam.NonlinearFactorGraph() for name in errors}
        values = gtsam.Values()
        for j, scan in enumerate(scans):
            values.insert(j, gtsam.Pose3())
            for i in range(max(0, j - 1 - settings.older_keyframes), j):
                init = _planar_T(*(rng.normal(size=3) * [0.01, 0.005, 2e-4]))
                match = match_scans(scans[i], scan, init, settings)
                assert not isinstance(match, str), match
                factor = between_factor(match, i, j, np.eye(4), np.eye(4), settings.huber_k)
                graphs["with older"].add(factor)
                if i == j - 1:
                    graphs["chain"].add(factor)
        for name, graph in graphs.items():
            graph.add(gtsam.NonlinearEqualityPose3(0, gtsam.Pose3()))
            result = gtsam.LevenbergMarquardtOptimizer(graph, values).optimize()
            errors[name].append(result.atPose3(5).x())
    rms = {name: float(np.sqrt(np.mean(np.square(e)))) for name, e in errors.items()}
    assert settings.older_keyframes == 3
    assert rms["with older"] < 0.7 * rms["chain"], rms


def _hall() -> o3d.t.geometry.RaycastingScene:
    """A 24 m × 8 m hall: two long walls and two end walls, corners within range."""
    mesh = o3d.geometry.TriangleMesh()
    for origin, size in (
        ((-12.0, 4.0, -5.0), (24.0, 1.0, 10.0)),
        ((-12.0, -5.0, -5.0), (24.0, 1.0, 10.0)),
        ((12.0, -5.0, -5.0), (1.0, 10.0, 10.0)),
        ((-13.0, -5.0, -5.0), (1.0, 10.0, 10.0)),
    ):
        mesh += o3d.geometry.TriangleMesh.create_box(*size).translate(origin)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return scene


@pytest.fixture(scope="module")
def hall_scans():
    scene = _hall()
    return _scan(scene, 0.0, 0.0, 0.0, seed=1), _scan(scene, *MOTION, seed=2)


def test_fine_gate_first_avoids_the_corner_bias(hall_scans):
    """With a 0.5 m gate, points near a corner pair with the other wall and pull a least
    squares match along the hall by a centimetre; the default schedule starts at 0.2 m and
    does not (the robust kernel, off here, would hide the gate's share)."""
    target, source = hall_scans
    init = _planar_T(MOTION[0] + 0.01, MOTION[1] - 0.005, MOTION[2])
    default = match_scans(target, source, init, ScanMatchSettings(robust_kernel_m=None))
    wide = match_scans(
        target, source, init, ScanMatchSettings(max_correspondence_m=(0.5,), robust_kernel_m=None)
    )
    assert not isinstance(default, str) and not isinstance(wide, str)
    assert abs(_error(default.T_t_s)[0]) < 0.003, _error(default.T_t_s)
    assert abs(_error(wide.T_t_s)[0]) > 0.008, _error(wide.T_t_s)


def test_wide_gate_is_the_fallback_for_a_poor_prediction(hall_scans):
    """0.3 m off in both directions, no point is within 0.2 m of its wall: the fine gate is
    refused, and the schedule's 0.5 m fallback finds the motion."""
    target, source = hall_scans
    init = _planar_T(MOTION[0] + 0.3, MOTION[1] + 0.3, MOTION[2])
    refused = match_scans(target, source, init, ScanMatchSettings(max_correspondence_m=(0.2,)))
    assert isinstance(refused, str) and refused.startswith("ICP fitness"), refused
    match = match_scans(target, source, init, ScanMatchSettings())
    assert not isinstance(match, str), match
    along, across, yaw = _error(match.T_t_s)
    assert abs(along) < 0.02 and abs(across) < 0.005 and abs(yaw) < 1e-3, (along, across, yaw)


def test_too_few_points_are_refused(street_scans):
    target, source = street_scans
    settings = ScanMatchSettings(min_points=5000)
    assert match_scans(target, source, _planar_T(*MOTION), settings) == "too few laser points"


TILT = Rotation.from_euler("xy", [3.0, 2.0], degrees=True).as_matrix()
"""A laser mounted 3° rolled and 2° pitched on a level body (the demo's rig: about 2°)."""


def _tilted_pair(scene, seed: int) -> tuple[np.ndarray, ...]:
    """Two scans of the tilted laser on a level body driven by ``MOTION``: body poses, the
    laser's mounting and each scan's points in the laser frame."""
    T_B_L = np.eye(4)
    T_B_L[:3, :3] = TILT
    T_W_Ba, T_W_Bb = np.eye(4), _planar_T(*MOTION)
    p_a = _points(scene, T_W_Ba @ T_B_L, seed)
    p_b = _points(scene, T_W_Bb @ T_B_L, seed + 1)
    return T_W_Ba, T_W_Bb, T_B_L, p_a, p_b


def test_tilted_laser_is_matched_without_a_sideways_bias():
    """Between the scans the tilted plane also moves along its normal (2.5 m × sin 2°), so
    its cut through a vertical wall slides sideways in the plane (× tan 3°: 4.6 mm): in the
    laser's own plane ICP reads that as sideways motion.  Levelled, the cut of a vertical
    wall is its footprint, and the body's motion comes back right through the factor."""
    scene = _street(seed=3)
    laser_frame, levelled = [], []
    for seed in range(0, 10, 2):
        T_W_Ba, T_W_Bb, T_B_L, p_a, p_b = _tilted_pair(scene, seed)
        truth_L = invert_T(T_W_Ba @ T_B_L) @ T_W_Bb @ T_B_L
        match = match_scans(planar_scan(p_a), planar_scan(p_b), truth_L, ScanMatchSettings())
        assert not isinstance(match, str), match
        laser_frame.append((invert_T(truth_L) @ match.T_t_s)[1, 3])
        T_a, T_b = (level_frame(T_W_B[:3, :3] @ TILT) for T_W_B in (T_W_Ba, T_W_Bb))
        T_B_F = [T_B_L @ T_a, T_B_L @ T_b]
        init = invert_T(T_B_F[0]) @ invert_T(T_W_Ba) @ T_W_Bb @ T_B_F[1]
        match = match_scans(
            planar_scan(p_a @ T_a[:3, :3]),
            planar_scan(p_b @ T_b[:3, :3]),
            init,
            ScanMatchSettings(),
        )
        assert not isinstance(match, str), match
        factor = between_factor(match, 0, 1, T_B_F[0], T_B_F[1], 1.345)
        error = invert_T(invert_T(T_W_Ba) @ T_W_Bb) @ factor.measured().matrix()
        levelled.append(error[1, 3])
        assert abs(error[0, 3]) < 0.02 and abs(np.arctan2(error[1, 0], error[0, 0])) < 1e-3
    assert abs(np.mean(laser_frame)) > 0.003, laser_frame  # measured −4.6 mm
    assert abs(np.mean(levelled)) < 0.001, levelled  # measured −0.2 mm


def test_a_laser_far_from_level_is_matched_in_its_own_plane():
    """A vertical laser's plane would collapse onto a line if levelled."""
    vertical = Rotation.from_euler("x", 90.0, degrees=True).as_matrix()
    np.testing.assert_array_equal(level_frame(vertical), np.eye(4))
    T_L_F = level_frame(TILT)
    np.testing.assert_allclose((TILT @ T_L_F[:3, :3])[:, 2], [0.0, 0.0, 1.0], atol=1e-12)
    np.testing.assert_array_equal(T_L_F[:3, 3], np.zeros(3))


def test_between_factor_noise_is_the_icp_covariance_seen_from_the_body():
    """ICP's covariance is of a left perturbation of ``T_t_s`` in the target's level frame;
    the factor's must be of the right perturbation of the body-frame relative pose that
    ``BetweenFactorPose3`` uses.  Checked by sampling, not by the adjoint formula: over a
    20 m link with a tilted, offset laser, a yaw error moves the far end sideways, and a
    wrong frame would put that coupling on the wrong axes."""
    rng = np.random.default_rng(5)
    T_t_s = np.eye(4)
    T_t_s[:3, :3] = Rotation.from_euler("z", 0.3).as_matrix()
    T_t_s[:3, 3] = (20.0, 1.5, 0.0)
    T_B_F = [np.eye(4), np.eye(4)]
    for T, tilt, lever in zip(
        T_B_F, (0.03, 0.05), ((1.2, -0.3, 0.8), (1.0, 0.2, 0.9)), strict=True
    ):
        T[:3, :3] = Rotation.from_euler("yx", (tilt, 0.2)).as_matrix()
        T[:3, 3] = lever
    sigmas = np.array([0.02, 0.02, 0.002, 0.01, 0.03, 0.02])
    corr = np.eye(6)
    corr[2, 4] = corr[4, 2] = 0.5
    cov_left = corr * np.outer(sigmas, sigmas)
    match = ScanMatch(T_t_s, np.linalg.inv(cov_left), 1.0, 0.0, 100, cov_left)
    factor = between_factor(match, 0, 1, T_B_F[0], T_B_F[1], 1.345)
    claimed = factor.noiseModel().noise().covariance()
    measured = gtsam.Pose3(factor.measured().matrix())
    deltas = rng.multivariate_normal(np.zeros(6), cov_left, size=20000)
    samples = np.array([
        gtsam.Pose3.Logmap(measured.between(gtsam.Pose3(
            T_B_F[0] @ gtsam.Pose3.Expmap(d).matrix() @ T_t_s @ invert_T(T_B_F[1])
        )))
        for d in deltas
    ])  # fmt: skip
    np.testing.assert_allclose(np.cov(samples.T), claimed, atol=0.03 * np.max(np.diag(claimed)))
    np.testing.assert_allclose(np.sqrt(np.diag(np.cov(samples.T))), np.sqrt(np.diag(claimed)),
                               rtol=0.03)  # fmt: skip


def test_prediction_gate_adds_the_prediction_covariance_to_icp_s():
    """A correction of 3 ICP sigmas along x alone is d² = 9; the prediction's own
    uncertainty along x (σ 4 cm beside ICP's 3 cm) brings it to 3² × 0.03² / 0.05²."""
    T = np.eye(4)
    T[:2, 3] = (2.59, 0.04)
    init = np.eye(4)
    init[:2, 3] = (2.50, 0.04)
    info = np.diag([1.0, 1.0, 1e6, 1.0 / 0.03**2, 1.0 / 0.01**2, 1.0])
    match = ScanMatch(T, info, 0.9, 0.01, 500, np.linalg.inv(info))
    assert prediction_chi2(match, init, np.zeros((2, 2))) == pytest.approx(9.0)
    widened = prediction_chi2(match, init, np.diag([0.04**2, 0.0]))
    assert widened == pytest.approx(0.09**2 / 0.05**2)

"""Simulated navigation datasets: layout, laser truth, images, determinism.

The laser check re-casts every beam against ``world.ply`` loaded from disk,
from the ground-truth pose interpolated at the beam's own time; it also
shows that the per-beam timing matters for the horizontal laser (one pose
per scan is wrong by more than the tolerance while the car moves; the
vertical laser's plane moves along its own normal, past walls parallel to
the street, so it sees little distortion).  The image check tracks corners
with KLT and compares the tracks with where the true geometry moves them.
"""

from __future__ import annotations

import filecmp
from pathlib import Path

import cv2
import numpy as np
import open3d as o3d
import pytest
from hybridnav.datasets.gnss import read_gnss
from hybridnav.datasets.native import open_native
from hybridnav.datasets.simulate import rig
from hybridnav.datasets.simulate.gnss_fixes import GnssModel, outage_windows, visible
from hybridnav.datasets.simulate.navigation import (
    LASER_OFFSET_NS,
    camera_config,
    make_session,
    simulate_navigation,
)
from hybridnav.datasets.simulate.navigation_options import navigation_config
from hybridnav.datasets.simulate.sensors_render import CameraModel, render_frame
from scipy.spatial.transform import Rotation, Slerp


@pytest.fixture(scope="module")
def noise_free(tmp_path_factory) -> Path:
    cfg = navigation_config(
        duration_s=5.0, image_scale=0.25, vertical_laser=True, gnss=True, noise_free=True, seed=2
    )
    return simulate_navigation(cfg, tmp_path_factory.mktemp("noise_free") / "session")


@pytest.fixture(scope="module")
def twins(tmp_path_factory) -> tuple[Path, Path, Path]:
    cfg = navigation_config(
        duration_s=3.0, image_scale=0.25, vertical_laser=True, gnss=True, seed=4
    )
    root = tmp_path_factory.mktemp("twins")
    a = simulate_navigation(cfg, root / "a" / "session")
    b = simulate_navigation(cfg, root / "b" / "session")
    c = simulate_navigation(cfg.model_copy(update={"seed": 5}), root / "c" / "session")
    return a, b, c


def _world(path: Path) -> o3d.t.geometry.RaycastingScene:
    mesh = o3d.io.read_triangle_mesh(str(path))
    assert len(mesh.triangles) > 1000
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return scene


class _TruePoses:
    """Ground-truth body poses interpolated at any time (linear position, slerp rotation)."""

    def __init__(self, states) -> None:
        self.t0 = int(states.t_ns[0])
        self.t = (states.t_ns - self.t0) * 1e-9
        self.p = states.p_W_B
        self.slerp = Slerp(self.t, Rotation.from_quat(states.q_W_B[:, [1, 2, 3, 0]]))

    def __call__(self, t_ns: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        t = (np.asarray(t_ns) - self.t0) * 1e-9
        p = np.column_stack([np.interp(t, self.t, self.p[:, k]) for k in range(3)])
        return self.slerp(t).as_matrix(), p


def _recast(world, poses, T_B_L, scan, cfg, at_ns=None) -> np.ndarray:
    times = scan.beam_times_ns if at_ns is None else np.full(scan.ranges.shape, at_ns)
    R_W_B, p_W_B = poses(times)
    R_W_L = R_W_B @ T_B_L[:3, :3]
    origins = p_W_B + R_W_B @ T_B_L[:3, 3]
    th = scan.angles
    dirs = np.einsum("nij,nj->ni", R_W_L, np.column_stack([np.cos(th), np.sin(th), 0 * th]))
    rays = np.column_stack([origins, dirs]).astype(np.float32)
    r = world.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(float)
    r[~((r >= cfg.range_min) & (r <= cfg.range_max))] = np.nan
    return r


def test_noise_free_ranges_equal_distances_to_world_ply(noise_free):
    ds = open_native(noise_free)
    gt = ds.ground_truth
    world = _world(gt.world_ply)
    poses = _TruePoses(gt.states)
    mountings = {"scan0": ds.cameras["cam0"].T_BS @ gt.T_C_L, "scan1": ds.lasers["scan1"].T_BS}
    last_state = int(gt.states.t_ns[-1])
    for name, T_B_L in mountings.items():
        cfg = ds.lasers[name]
        checked, distorted = 0, 0
        for scan in ds.scans(name):
            if scan.beam_times_ns[-1] > last_state:
                continue
            expected = _recast(world, poses, T_B_L, scan, cfg)
            got = scan.ranges.astype(float)
            same = np.isfinite(got) == np.isfinite(expected)
            assert same.mean() > 0.999, f"{name} returns differ from world.ply"
            both = np.isfinite(got) & np.isfinite(expected)
            assert both.sum() > 500
            assert np.max(np.abs(got[both] - expected[both])) < 1e-3
            one_pose = _recast(world, poses, T_B_L, scan, cfg, at_ns=scan.t_ns)
            ok = np.isfinite(one_pose) & both
            distorted += int(np.max(np.abs(one_pose[ok] - got[ok])) > 5e-3)
            checked += 1
        assert checked >= 150
        if name == "scan0":
            assert distorted > 40, "no motion distortion while driving"


def test_layout_and_mounting(noise_free):
    ds = open_native(noise_free)
    assert ds.info.kind == "navigation" and ds.info.name == "session"
    assert set(ds.sensors) == {"cam0", "scan0", "scan1", "imu0"}
    T_B_C = rig.T_B_C()
    np.testing.assert_allclose(ds.cameras["cam0"].T_BS, T_B_C)
    np.testing.assert_allclose(ds.lasers["scan0"].T_BS, T_B_C @ rig.nominal_T_C_L())
    np.testing.assert_allclose(ds.ground_truth.T_C_L, rig.true_T_C_L())
    assert ds.cameras["cam0"].resolution == (256, 192)
    imu = ds.imus["imu0"]
    for key, value in rig.IMU_GRADES["adis16448"].items():
        assert getattr(imu, key) == value
    arrays = ds.imu_arrays("imu0")
    np.testing.assert_array_equal(arrays.t_ns, ds.ground_truth.states.t_ns)
    assert np.all(np.diff(arrays.t_ns) == 5_000_000)
    scans = list(ds.scans("scan0"))
    assert len(scans) == 200 and (scans[0].t_ns - arrays.t_ns[0]) == LASER_OFFSET_NS
    assert scans[0].time_increment == pytest.approx(1.0 / 40.0 / 1440.0)
    frames = list(ds.frames("cam0"))
    assert len(frames) == 50 and frames[0].image().shape == (192, 256)


def test_gnss_fixes_and_outages(noise_free):
    fixes = read_gnss(noise_free)
    assert fixes is not None and len(fixes) == 5 and fixes.sigma_m == 1.0
    ds = open_native(noise_free)
    assert ds.gnss is not None  # a stream of the dataset (what the fuse stage reads)
    np.testing.assert_array_equal(ds.gnss.t_ns, fixes.t_ns)
    np.testing.assert_array_equal(ds.gnss.p_W, fixes.p_W)
    states = ds.ground_truth.states
    at = np.searchsorted(states.t_ns, fixes.t_ns)
    np.testing.assert_allclose(fixes.p_W, states.p_W_B[at], atol=1e-9)
    windows = outage_windows(GnssModel(), 3600.0, np.random.default_rng(0))
    t = np.arange(0.0, 3600.0)
    up = visible(t, windows)
    assert 0.4 < up.mean() < 0.9 and windows.shape[0] > 20
    assert not up[(t >= windows[0, 0]) & (t < windows[0, 1])].any()


def test_same_seed_gives_byte_identical_datasets(twins):
    a, b, _ = twins
    files_a = sorted(p.relative_to(a) for p in a.rglob("*") if p.is_file())
    files_b = sorted(p.relative_to(b) for p in b.rglob("*") if p.is_file())
    assert files_a == files_b and len(files_a) > 30
    different = [str(f) for f in files_a if not filecmp.cmp(a / f, b / f, shallow=False)]
    assert not different


def test_different_seeds_give_different_drives_and_noise(twins):
    a, _, c = twins
    ds_a, ds_c = open_native(a), open_native(c)
    p_a, p_c = ds_a.ground_truth.states.p_W_B, ds_c.ground_truth.states.p_W_B
    assert np.linalg.norm(p_a[0] - p_c[0]) > 1.0
    assert not np.array_equal(ds_a.imu_arrays().gyro, ds_c.imu_arrays().gyro)
    r_a = np.load(a / "scan0" / "ranges.npy")
    r_c = np.load(c / "scan0" / "ranges.npy")
    assert not np.array_equal(np.nan_to_num(r_a), np.nan_to_num(r_c))


def test_images_have_corners_that_move_with_the_true_geometry():
    cfg = navigation_config(duration_s=10.0, image_scale=0.5, noise_free=False, seed=1)
    session = make_session(cfg)
    camera = CameraModel(camera_config(cfg))
    rng = np.random.default_rng(0)
    t1, t2 = 8.0, 8.1
    assert np.linalg.norm(session.trajectory.kinematics(np.array([t1])).v_W_B) > 1.0
    img1 = render_frame(session.scene, session.trajectory, camera, t1, rng)
    img2 = render_frame(session.scene, session.trajectory, camera, t2, rng)
    corners = cv2.goodFeaturesToTrack(img1, 500, 0.01, 8)
    assert corners is not None and len(corners) > 200
    tracked, status, _ = cv2.calcOpticalFlowPyrLK(img1, img2, corners, None)
    back, status_b, _ = cv2.calcOpticalFlowPyrLK(img2, img1, tracked, None)
    good = (status[:, 0] == 1) & (status_b[:, 0] == 1)
    good &= np.linalg.norm((back - corners)[:, 0], axis=1) < 0.5
    assert good.mean() > 0.7
    uv1, uv2 = corners[good, 0].astype(float), tracked[good, 0].astype(float)

    def T_W_C(t):
        kin = session.trajectory.kinematics(np.array([t]))
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = kin.R_W_B[0], kin.p_W_B[0]
        return T @ camera.config.T_BS

    K = camera.config.K
    A, B = T_W_C(t1), T_W_C(t2)
    rays_C = np.column_stack([uv1, np.ones(len(uv1))]) @ np.linalg.inv(K).T
    rays_C /= np.linalg.norm(rays_C, axis=1, keepdims=True)
    dirs_W = rays_C @ A[:3, :3].T
    rays = np.column_stack([np.broadcast_to(A[:3, 3], dirs_W.shape), dirs_W]).astype(np.float32)
    depth = session.scene.raycaster.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy()
    hit = np.isfinite(depth)
    X_W = A[:3, 3] + dirs_W[hit] * depth[hit, None]
    X_C2 = (X_W - B[:3, 3]) @ B[:3, :3]
    uv_pred = X_C2 @ K.T
    uv_pred = uv_pred[:, :2] / uv_pred[:, 2:]
    err = np.linalg.norm(uv_pred - uv2[hit], axis=1)
    assert np.median(err) < 0.3, "features do not stay on their 3-D surface points"
    assert np.mean(err < 1.0) > 0.85
    flow = np.linalg.norm(uv2 - uv1, axis=1)
    assert np.median(flow) > 1.0, "the test needs motion to mean anything"


def test_a_failure_mid_session_leaves_no_output(tmp_path, monkeypatch):
    from hybridnav.datasets.simulate import navigation

    calls = {"n": 0}
    real = navigation.render_frame

    def failing(*args, **kwargs):
        calls["n"] += 1
        if calls["n"] == 7:
            raise RuntimeError("renderer broke")
        return real(*args, **kwargs)

    monkeypatch.setattr(navigation, "render_frame", failing)
    cfg = navigation_config(duration_s=2.0, image_scale=0.25)
    with pytest.raises(RuntimeError, match="renderer broke"):
        simulate_navigation(cfg, tmp_path / "session")
    assert not list(tmp_path.iterdir()), "a half-written session was left behind"

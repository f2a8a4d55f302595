"""Initialisation without rest: a moving start solved from laser + IMU, a later standstill used.

Noise-free simulated sessions without camera (cheap), seeds no benchmark uses.  The truth
is read only to check: the estimator sees the IMU, the scans and the gauge (yaw and
position of the first pose, which nothing observes)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hybridnav.datasets.native import open_native
from hybridnav.stages.fuse import stage as fuse_stage
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.initialise import initial_state
from hybridnav.stages.fuse.keyframe_pass import KeyframePass
from scipy.spatial.transform import Rotation


def _simulate(root: Path, **options) -> Path:
    from hybridnav.datasets.simulate.navigation import simulate_navigation
    from hybridnav.datasets.simulate.navigation_options import navigation_config

    config = navigation_config(noise_free=True, camera_rate_hz=0.0, start="moving", **options)
    return simulate_navigation(config, root)


@pytest.fixture(scope="module")
def moving_start(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """8 s at ~8.8 m/s from the first sample (seed 77: no stop in it)."""
    return _simulate(tmp_path_factory.mktemp("init") / "moving", duration_s=8.0, seed=77)


@pytest.fixture(scope="module")
def stop_later(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Seed 70 moving start: braking, then a 5.5 s stop from t = 7.1 s."""
    return _simulate(tmp_path_factory.mktemp("init") / "stop", duration_s=14.0, seed=70)


def _init_and_truth(path: Path, config: FuseConfig | None = None):
    config = config or FuseConfig()
    ds = open_native(path)
    rig = fuse_stage.sensor_rig(ds, None, None)
    inputs, truth = fuse_stage._inputs(ds, config, rig)
    run = KeyframePass(inputs, config, None)
    t0 = int(inputs.imu.t_ns[0])
    gauge = inputs.gauge(np.array([t0]))[0]
    init = initial_state(
        run.timeline,
        run.params,
        t0,
        inputs.gravity,
        config.init,
        None,
        gauge,
        inputs.early_scans,
        config.scan_matching,
    )
    ypr = Rotation.from_matrix(gauge[:3, :3]).as_euler("ZYX", degrees=True)
    return init, np.array([ypr[2], ypr[1]]), truth.v_W_B[0]


def _tilt_deg(init) -> np.ndarray:
    ypr = Rotation.from_matrix(init.pose.rotation().matrix()).as_euler("ZYX", degrees=True)
    return np.array([ypr[2], ypr[1]])


def test_moving_start_recovers_velocity_and_tilt(moving_start):
    init, tilt_true, v_true = _init_and_truth(moving_start)
    assert init.start == "dynamic", init.notes
    assert np.linalg.norm(v_true) > 5.0
    np.testing.assert_allclose(_tilt_deg(init), tilt_true, atol=0.1)
    assert abs(np.linalg.norm(init.velocity) - np.linalg.norm(v_true)) < 0.05
    # Direction: within the laser's declared (nominal) mounting yaw, off the true one by ~0.5°
    # (without a camera no calibration applies; scan0/sensor.yaml's T_BS is the drawing's).
    assert np.linalg.norm(init.velocity[:2] - v_true[:2]) < 0.015 * np.linalg.norm(v_true)
    q = init.quality
    assert q["matches_accepted"] >= 0.9 * (q["scans"] - 1)
    assert q["speed_sigma_m_s"] < 0.2 and q["imu_chi2_per_dof"] < 1.0


def test_without_the_laser_a_moving_start_says_it_has_no_velocity(moving_start):
    config = FuseConfig.model_validate({"init": {"static_search_s": 0.0}})
    ds = open_native(moving_start)
    rig = fuse_stage.sensor_rig(ds, None, None)
    inputs, _ = fuse_stage._inputs(ds, config, rig)
    run = KeyframePass(inputs, config, None)
    t0 = int(inputs.imu.t_ns[0])
    init = initial_state(run.timeline, run.params, t0, inputs.gravity, config.init)
    assert init.start == "moving" and not init.static
    assert np.allclose(init.velocity, 0.0) and init.velocity_sigma >= 1.0
    assert any("no laser scans" in n for n in init.notes)


def test_standstill_after_the_start_is_found_and_carried_back(stop_later):
    init, tilt_true, v_true = _init_and_truth(stop_later)
    assert init.start == "static_later", init.notes
    assert 6.0 <= init.quality["window_start_s"] < 9.0  # braking ends at 7.1 s
    np.testing.assert_allclose(_tilt_deg(init), tilt_true, atol=0.05)
    assert np.linalg.norm(init.velocity - v_true) < 0.05 * np.linalg.norm(v_true)

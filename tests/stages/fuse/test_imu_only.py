"""IMU-only dead reckoning and IMU spans: against GTSAM's own NavState prediction."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from fuse_synthetic import GRAVITY, scenario_imu
from hybridnav.stages.fuse.config import ImuSettings, InitSettings
from hybridnav.stages.fuse.imu import ImuTimeline, preintegration_params
from hybridnav.stages.fuse.initialise import InitialState
from hybridnav.stages.fuse.trajectories import imu_only_trajectory

BIAS = gtsam.imuBias.ConstantBias(np.array([0.05, -0.03, 0.02]), np.array([1e-3, -2e-3, 5e-4]))
T0_NS = 1_700_000_000_123_456_789
"""An epoch-like start: 19-digit times must not lose precision."""


def _initial(
    nav: gtsam.NavState, bias: gtsam.imuBias.ConstantBias, t_ns: int = T0_NS
) -> InitialState:
    """The dead-reckoning start: a known state (the truth's) and bias."""
    return InitialState(
        t_ns=t_ns,
        pose=nav.pose(),
        velocity=nav.velocity(),
        bias=bias,
        pose_covariance=np.eye(6),
        velocity_sigma=1.0,
        bias_sigmas=np.ones(6),
        static=False,
    )


@pytest.fixture(scope="module")
def setup(turning_scenario, imu_config):
    imu = scenario_imu(turning_scenario, 20.0, BIAS, T0_NS)
    params = preintegration_params(imu_config, GRAVITY, ImuSettings())
    return ImuTimeline(imu), params


def test_imu_only_equals_one_navstate_prediction(setup, turning_scenario):
    timeline, params = setup
    t_end = T0_NS + 17_345_678_901  # not on a sample: the last sample is split
    times, poses = imu_only_trajectory(
        timeline, params, _initial(turning_scenario.navState(0.0), BIAS), t_end, 1
    )
    assert times[0] == T0_NS and times[-1] == t_end
    pim = gtsam.PreintegratedCombinedMeasurements(params, BIAS)
    timeline.integrate(pim, timeline.span(T0_NS, t_end))
    predicted = pim.predict(turning_scenario.navState(0.0), BIAS).pose()
    np.testing.assert_allclose(poses[-1][:3, 3], predicted.translation(), atol=1e-6)
    np.testing.assert_allclose(poses[-1][:3, :3], predicted.rotation().matrix(), atol=1e-9)


def test_imu_only_follows_the_scenario_with_the_right_bias(setup, turning_scenario):
    timeline, params = setup
    t_end = T0_NS + 20_000_000_000
    times, poses = imu_only_trajectory(
        timeline, params, _initial(turning_scenario.navState(0.0), BIAS), t_end, 10
    )
    truth = turning_scenario.pose(20.0)
    # 100 m of travel: 8 mm off (GTSAM's scenario turns its specific force within a sample
    # in a way the first-order correction does not follow); 22 mm with a zero-order hold.
    np.testing.assert_allclose(poses[-1][:3, 3], truth.translation(), atol=0.015)
    assert np.all(np.diff(times) > 0)


def test_imu_only_drifts_with_a_wrong_bias(setup, turning_scenario):
    timeline, params = setup
    t_end = T0_NS + 20_000_000_000
    wrong = gtsam.imuBias.ConstantBias()
    _, poses = imu_only_trajectory(
        timeline, params, _initial(turning_scenario.navState(0.0), wrong), t_end, 10
    )
    error = np.linalg.norm(poses[-1][:3, 3] - turning_scenario.pose(20.0).translation())
    assert error > 5.0  # 0.05 m/s² over 20 s is already 10 m: the baseline is honest


@pytest.fixture(scope="module")
def noise_free_drive(tmp_path_factory: pytest.TempPathFactory):
    """30 s of the demo's route without any sensor error: a start, a stop, a turn at
    0.6 rad/s and 8.8 m/s after it (no camera: only the IMU is read)."""
    from hybridnav.datasets.native import open_native
    from hybridnav.datasets.simulate.navigation import simulate_navigation
    from hybridnav.datasets.simulate.navigation_options import navigation_config

    config = navigation_config(
        scene="urban", duration_s=30.0, seed=1, noise_free=True, camera_rate_hz=0.0
    )
    return open_native(simulate_navigation(config, tmp_path_factory.mktemp("drive") / "drive"))


def test_dead_reckoning_of_exact_samples_follows_the_truth(noise_free_drive):
    """The simulator writes each sample at its instant; integrated as such, exact samples
    give back the truth (with a zero-order hold: 37 mm after 29 s; with the mean of two
    samples but the force turned by the piece's start rotation: 45 mm)."""
    ds = noise_free_drive
    imu = ds.imu_arrays()
    timeline = ImuTimeline(imu)
    params = preintegration_params(ds.imus["imu0"], ds.info.gravity, ImuSettings())
    truth = ds.ground_truth.states
    t0 = int(imu.t_ns[0])
    start = gtsam.Pose3(truth.poses_at(np.array([t0]))[0])
    # The route starts at rest; the simulator's samples carry no bias.
    initial = _initial(gtsam.NavState(start, np.zeros(3)), gtsam.imuBias.ConstantBias(), t0)
    times, poses = imu_only_trajectory(timeline, params, initial, t0 + 29_000_000_000, 200)
    true_poses = truth.poses_at(times)
    errors = np.linalg.norm(poses[:, :3, 3] - true_poses[:, :3, 3], axis=1)
    assert errors.max() < 0.002
    rotation = [
        np.linalg.norm(gtsam.Rot3.Logmap(gtsam.Rot3(a[:3, :3]).between(gtsam.Rot3(b[:3, :3]))))
        for a, b in zip(poses, true_poses, strict=True)
    ]
    assert max(rotation) < 1e-5


def test_span_splits_samples_at_arbitrary_times(setup):
    timeline, _ = setup
    a, b = T0_NS + 12_345_678, T0_NS + 1_000_001_000
    span = timeline.span(a, b)
    assert span.dt.sum() == pytest.approx((b - a) * 1e-9, abs=1e-12)
    assert span.dt[0] < 0.005 and span.dt[-1] < 0.005
    assert timeline.span(a, a).dt.size == 0


def test_static_window_gravity_alignment(imu_config):
    from hybridnav.stages.fuse.initialise import initial_state

    start = gtsam.Pose3(gtsam.Rot3.Ypr(0.7, 0.05, -0.08), np.zeros(3))
    still = gtsam.ConstantTwistScenario(np.zeros(3), np.zeros(3), start)
    bias = gtsam.imuBias.ConstantBias(np.zeros(3), np.array([2e-3, -1e-3, 3e-3]))
    timeline = ImuTimeline(scenario_imu(still, 3.0, bias))
    params = preintegration_params(imu_config, GRAVITY, ImuSettings())
    init = initial_state(timeline, params, 0, GRAVITY, InitSettings())
    assert init.static
    ypr = init.pose.rotation().ypr()
    assert ypr[0] == pytest.approx(0.0) and ypr[1:] == pytest.approx([0.05, -0.08], abs=1e-6)
    np.testing.assert_allclose(init.bias.gyroscope(), bias.gyroscope(), atol=1e-9)
    np.testing.assert_allclose(init.velocity, 0.0)

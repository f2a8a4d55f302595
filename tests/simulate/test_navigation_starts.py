"""Sessions that do not begin at rest: a moving start and a segment cut from a longer drive."""

from __future__ import annotations

import numpy as np
import pytest
from hybridnav.datasets.errors import ConfigError
from hybridnav.datasets.native import open_native
from hybridnav.datasets.simulate.navigation import make_session, simulate_navigation
from hybridnav.datasets.simulate.navigation_options import navigation_config
from hybridnav.datasets.simulate.route import plan_drive
from hybridnav.datasets.simulate.scene import build_scene
from hybridnav.datasets.simulate.trajectory import SegmentTrajectory


def test_default_start_is_at_rest():
    kin = make_session(navigation_config(duration_s=30.0, seed=4)).trajectory.kinematics(
        np.array([0.0, 1.0])
    )
    assert np.abs(kin.v_W_B).max() == 0.0 and np.abs(kin.w_B).max() == 0.0


@pytest.mark.parametrize("scene", ["urban", "corridor"])
def test_moving_start_has_speed_and_sway_at_the_first_sample(scene):
    session = make_session(navigation_config(scene=scene, duration_s=30.0, seed=4, start="moving"))
    kin = session.trajectory.kinematics(np.array([0.0]))
    assert np.linalg.norm(kin.v_W_B[0]) > 1.0
    assert np.linalg.norm(kin.w_B[0]) > 1e-3  # road vibration scales with speed


def test_segment_is_the_drive_shifted_in_time():
    rng = np.random.default_rng(8)
    scene = build_scene("urban", rng)
    drive = plan_drive(scene.roads, 90.0, rng)
    segment = SegmentTrajectory(drive, 37.25)
    t = np.linspace(0.0, 50.0, 101)
    a, b = segment.kinematics(t), drive.kinematics(t + 37.25)
    np.testing.assert_array_equal(a.t, t)
    np.testing.assert_array_equal(a.p_W_B, b.p_W_B)
    np.testing.assert_array_equal(a.R_W_B, b.R_W_B)
    assert segment.duration_s == pytest.approx(drive.duration_s - 37.25)


def test_segment_session_records_its_options_and_starts_in_motion(tmp_path):
    config = navigation_config(
        duration_s=1.0, seed=2, start_offset_s=20.0, camera_rate_hz=0.0, start="moving"
    )
    ds = open_native(simulate_navigation(config, tmp_path / "segment"))
    assert ds.info.notes["start"] == "moving" and ds.info.notes["start_offset_s"] == 20.0
    truth = ds.ground_truth.states
    drive = make_session(config).trajectory.drive.kinematics(np.array([20.0]))
    np.testing.assert_allclose(truth.p_W_B[0], drive.p_W_B[0], atol=1e-9)
    np.testing.assert_allclose(truth.v_W_B[0], drive.v_W_B[0], atol=1e-9)


def test_unknown_start_is_one_clear_error():
    with pytest.raises(ConfigError, match=r"--start.*unknown start 'sideways'"):
        navigation_config(start="sideways")

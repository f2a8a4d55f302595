"""The estimator on synthetic IMU + GNSS: batch and incremental agree; failures are named."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from fuse_synthetic import GRAVITY, scenario_imu
from hybridnav.datasets.errors import FusionError
from hybridnav.datasets.gnss import GnssFixes
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.estimator import fuse
from hybridnav.stages.fuse.interface import FusionInputs

DURATION_S = 30.0
BIAS = gtsam.imuBias.ConstantBias(np.array([0.04, -0.02, 0.03]), np.array([5e-4, -3e-4, 2e-4]))


@pytest.fixture(scope="module")
def inputs(turning_scenario, imu_config) -> FusionInputs:
    imu = scenario_imu(turning_scenario, DURATION_S, BIAS)
    rng = np.random.default_rng(7)
    t_fix = np.arange(0.0, DURATION_S, 1.0)
    p = np.array([turning_scenario.pose(t).translation() for t in t_fix])
    gnss = GnssFixes(np.round(t_fix * 1e9).astype(np.int64), p + rng.normal(0, 0.05, p.shape), 0.05)
    return FusionInputs(imu, imu_config, GRAVITY, gnss)


@pytest.fixture(scope="module")
def both(inputs):
    config = FuseConfig.model_validate({"solver": {"method": "both"}})
    return fuse(inputs, config)


def test_batch_and_incremental_agree(both):
    cmp = both.solver_comparison
    assert cmp is not None
    assert cmp["max_position_difference_m"] < 0.01
    assert cmp["max_rotation_difference_deg"] < 0.2  # yaw is weakly observable from GNSS alone
    assert cmp["graph_error_batch"] <= cmp["graph_error_incremental"] + 1e-6


def test_gnss_aided_estimate_is_close_to_the_truth(both, turning_scenario):
    t_s = both.keyframe_t_ns * 1e-9
    truth = np.array([turning_scenario.pose(t).translation() for t in t_s])
    error = np.linalg.norm(both.poses[:, :3, 3] - truth, axis=1)
    assert np.sqrt(np.mean(error**2)) < 0.05
    # Horizontal accelerometer bias trades against tilt over a short run; the vertical does not.
    assert both.biases[-1][2] == pytest.approx(BIAS.accelerometer()[2], abs=0.01)
    assert both.counts["added"]["gnss"] == 30 and both.counts["added"]["imu"] == 29


def test_covariances_are_symmetric_positive_definite(both):
    assert both.covariances is not None and both.covariances.shape == (30, 6, 6)
    for P in both.covariances:
        np.testing.assert_allclose(P, P.T, atol=1e-12)
        assert np.linalg.eigvalsh(P).min() > 0


def test_fixed_lag_smoother_gives_nearly_the_same_answer(inputs, both):
    config = FuseConfig.model_validate({"solver": {"fixed_lag_s": 8.0}})
    lagged = fuse(inputs, config)
    diff = np.linalg.norm(lagged.poses[:, :3, 3] - both.poses[:, :3, 3], axis=1)
    assert diff.max() < 0.1
    assert lagged.covariances is not None


def test_fixed_lag_smoother_bridges_a_gap_longer_than_its_lag(inputs):
    """Keyframes fall on the fixes here: without fixes from 10 to 21 s, two keyframes are
    13 s apart, and the one before the gap must leave the 8 s window the moment the one
    after it arrives (it used to be asked for before the smoother had it)."""
    gnss = inputs.gnss
    assert gnss is not None
    t_s = (gnss.t_ns - gnss.t_ns[0]) * 1e-9
    keep = (t_s < 10.0) | (t_s > 21.0)
    fixes = GnssFixes(gnss.t_ns[keep], gnss.p_W[keep], gnss.sigma_m)
    gapped = FusionInputs(inputs.imu, inputs.imu_config, inputs.gravity, fixes)
    batch = fuse(gapped, FuseConfig.model_validate({"solver": {"method": "batch"}}))
    lagged = fuse(gapped, FuseConfig.model_validate({"solver": {"fixed_lag_s": 8.0}}))
    assert np.diff(lagged.keyframe_t_ns).max() == pytest.approx(13e9)
    np.testing.assert_array_equal(lagged.keyframe_t_ns, batch.keyframe_t_ns)
    diff = np.linalg.norm(lagged.poses[:, :3, 3] - batch.poses[:, :3, 3], axis=1)
    assert diff.max() < 0.1
    assert lagged.covariances is not None


def test_graph_without_rotation_constraint_names_the_keyframe(inputs):
    config = FuseConfig.model_validate({"factors": {"imu": False}})
    with pytest.raises(FusionError, match=r"near keyframe 1 \(t = 1\.000 s, key x1\): pose not"):
        fuse(inputs, config)


def test_a_fixed_lag_shorter_than_the_oldest_scan_match_is_refused():
    """A match to an older keyframe's scan is added one update late at most; the smoother
    must still hold that keyframe, or GTSAM would be handed a factor on a marginalised key."""
    with pytest.raises(ValueError, match="older_keyframes"):
        FuseConfig.model_validate({"scan_matching": {"older_keyframes": 40}})
    FuseConfig.model_validate({"scan_matching": {"older_keyframes": 37}})

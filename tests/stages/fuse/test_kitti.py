"""KITTI IMU + GPS (gtsam's example data) read by our reader and fused by our estimator."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from hybridnav.datasets.errors import DatasetError, FusionError
from hybridnav.datasets.kitti import GPS_FILE, IMU_FILE, METADATA_FILE, example_file, read_kitti
from hybridnav.stages.fuse.kitti_run import KITTI_CONFIG, fuse_kitti, with_outage

OUTAGE_START_S, OUTAGE_LENGTH_S = 200.0, 30.0


@pytest.fixture(scope="module")
def session():
    return read_kitti()


@pytest.fixture(scope="module")
def fused(session):
    return fuse_kitti(session=session)


def test_reader_reports_both_traps_and_keeps_every_sample(session):
    assert session.imu.t_ns.size == 46968 and len(session.gnss) == 470
    assert any("dt equals the timestamp" in n for n in session.notes)
    assert any("IMU gap of 1.920 s" in n for n in session.notes)
    intervals = np.diff(session.imu.t_ns) * 1e-9
    assert intervals.max() == pytest.approx(1.9196, abs=1e-3)
    assert np.median(intervals) == pytest.approx(0.01, abs=1e-3)
    assert session.imu.accel[0, 2] == pytest.approx(9.80533438749)
    assert session.imu_config.accelerometer_noise_density == 0.01


def test_reader_names_the_broken_line(tmp_path: Path):
    for name in (IMU_FILE, GPS_FILE, METADATA_FILE):
        shutil.copy(example_file(name), tmp_path / name)
    lines = (tmp_path / IMU_FILE).read_text().splitlines()
    lines[5] = lines[5].rsplit(" ", 1)[0]
    (tmp_path / IMU_FILE).write_text("\n".join(lines) + "\n")
    with pytest.raises(DatasetError, match="line 6: 7 fields, expected 8"):
        read_kitti(tmp_path)


def test_every_tenth_fix_gives_submetre_error_on_the_other_nine(fused):
    result, metrics = fused
    assert metrics["used"] == 46 and metrics["fixes"] == 460
    assert metrics["rmse_unused_m"] <= 0.8
    assert result.counts["added"]["gnss"] == 46
    assert result.counts["added"]["imu"] == result.keyframe_t_ns.size - 1
    assert any("skips the first 1.920 s" in n for n in result.notes)


def test_gps_outage_drift_is_reported(fused):
    _, clean = fused
    _, metrics = fuse_kitti(with_outage(KITTI_CONFIG, OUTAGE_START_S, OUTAGE_LENGTH_S))
    (outage,) = metrics["outages"]
    assert outage["fixes"] == 30
    assert outage["max_error_m"] > 3 * clean["rmse_unused_m"]
    assert outage["max_error_m"] < 50.0


def test_cholesky_failure_is_a_fusion_error_naming_the_keyframe(session):
    cholesky = KITTI_CONFIG.model_copy(
        update={"solver": KITTI_CONFIG.solver.model_copy(update={"factorization": "CHOLESKY"})}
    )
    with pytest.raises(
        FusionError, match=r"near keyframe \d+ \(t = 4654\d\.\d{3} s, key [xvb]\d+\)"
    ):
        fuse_kitti(cholesky, session)

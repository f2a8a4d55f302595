"""``hybridnav run KITTI_FOLDER --out OUT``: KITTI IMU + GPS through the runner, like any
navigation session (trajectories, metrics, report, recording), reproducing 0.75 m."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hybridnav.datasets.kitti import GPS_FILE, IMU_FILE, METADATA_FILE, example_file
from hybridnav.datasets.open import dataset_format, open_dataset
from hybridnav.stages.fuse.kitti_run import KITTI_CONFIG, with_outage

OUTAGE = (200.0, 30.0)


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "hybridnav.pipeline.cli", *args],
        capture_output=True, text=True, timeout=900, env={**os.environ, "COLUMNS": "200"},
    )  # fmt: skip


def _run(folder: Path, out: Path, config: Path, *extra: str) -> subprocess.CompletedProcess:
    return _cli("run", str(folder), "--out", str(out), "--config", str(config), *extra)


@pytest.fixture(scope="module")
def kitti_folder(tmp_path_factory) -> Path:
    folder = tmp_path_factory.mktemp("kitti") / "KITTI"
    folder.mkdir()
    for name in (IMU_FILE, GPS_FILE, METADATA_FILE):
        shutil.copy(example_file(name), folder / name)
    return folder


def _config(path: Path, fuse) -> Path:
    path.write_text(yaml.safe_dump({"fuse": fuse.model_dump(mode="json")}), encoding="utf-8")
    return path


@pytest.fixture(scope="module")
def clean(kitti_folder: Path, tmp_path_factory) -> Path:
    tmp = tmp_path_factory.mktemp("kitti-out")
    config = _config(tmp / "kitti.yaml", KITTI_CONFIG)
    proc = _run(kitti_folder, tmp / "out", config, "--trajectory-format", "kitti")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert f"KITTI: outputs in {tmp / 'out' / 'KITTI'}" in proc.stdout  # the run summary says where
    return tmp / "out" / "KITTI"


def test_folder_is_a_navigation_dataset(kitti_folder: Path) -> None:
    assert dataset_format(kitti_folder) == "kitti"
    ds = open_dataset(kitti_folder)
    assert ds.info.kind == "navigation" and list(ds.imus) == ["imu0"]
    assert ds.gnss is not None and len(ds.gnss) == 470
    assert ds.record_counts["imu0"] == 46968
    assert any("IMU gap of 1.920 s" in w for w in ds.warnings)


def test_run_reproduces_the_075_m_rmse_on_unused_fixes(clean: Path) -> None:
    gnss = json.loads((clean / "fuse_metrics.json").read_text())["gnss"]
    assert gnss["used"] == 46 and gnss["fixes"] == 460
    assert 0.70 < gnss["rmse_unused_m"] < 0.76
    outputs = ("trajectory_fused.tum", "trajectory_fused_dense.tum", "trajectory_imu_only.tum")
    outputs += ("report.html", "report.md", "metrics.json", "recording.rrd", "map_metrics.json")
    for name in outputs:
        assert (clean / name).stat().st_size > 0, name
    assert json.loads((clean / "map_metrics.json").read_text())["points"] == 0
    md = (clean / "report.md").read_text()
    shown = re.search(r"^\| gnss\.rmse_unused_m \| ([\d.]+) \|", md, re.M)
    assert shown is not None and abs(float(shown.group(1)) - gnss["rmse_unused_m"]) < 1e-3
    # Without a truth the section says what it can: path length, no "truth" in the caption.
    assert "Top view of the fused and the IMU-only trajectories." in md
    length = float(re.search(r"^\| fused \| ([\d.]+) \|", md, re.M).group(1))
    assert 3500 < length < 3800  # the GPS track is 3.69 km


def test_outage_drift_is_reported(kitti_folder: Path, clean: Path, tmp_path: Path) -> None:
    config = _config(tmp_path / "outage.yaml", with_outage(KITTI_CONFIG, *OUTAGE))
    proc = _run(kitti_folder, tmp_path / "out", config)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    metrics = json.loads((tmp_path / "out" / "KITTI" / "fuse_metrics.json").read_text())
    (outage,) = metrics["gnss"]["outages"]
    clean_rmse = json.loads((clean / "fuse_metrics.json").read_text())["gnss"]["rmse_unused_m"]
    assert outage["fixes"] == 30
    assert 3 * clean_rmse < outage["max_error_m"] < 50.0


def test_trajectory_format_kitti_reads_back_as_the_tum_poses(clean: Path) -> None:
    from evo.tools import file_interface

    tum = file_interface.read_tum_trajectory_file(str(clean / "trajectory_fused.tum"))
    kitti = file_interface.read_kitti_poses_file(str(clean / "trajectory_fused.kitti.txt"))
    assert kitti.num_poses == tum.num_poses
    for a, b in zip(kitti.poses_se3, tum.poses_se3, strict=True):
        np.testing.assert_allclose(a, b, rtol=0, atol=1e-12)


def test_calibrate_on_a_navigation_dataset_is_an_error(kitti_folder: Path, tmp_path: Path) -> None:
    proc = _cli("calibrate", str(kitti_folder), "--out", str(tmp_path / "out"), "--no-report")
    assert proc.returncode == 2
    assert proc.stderr.strip().splitlines() == [
        "error: calibrate does not apply to KITTI (another kind of session): nothing ran"
    ]

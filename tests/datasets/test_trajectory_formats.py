"""``--trajectory-format``: TUM files also as KITTI and EuRoC, read back by evo's readers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from evo.tools import file_interface
from hybridnav.datasets.errors import InputError
from hybridnav.datasets.trajectory_formats import OutputFormat, convert_trajectories
from scipy.spatial.transform import Rotation


@pytest.fixture
def folder(tmp_path: Path) -> Path:
    rng = np.random.default_rng(5)
    n = 50
    t = 1.7e9 + np.arange(n) * 0.05
    q = Rotation.from_rotvec(rng.normal(0, 1, (n, 3))).as_quat()
    table = np.c_[t, rng.normal(0, 10, (n, 3)), q]
    np.savetxt(tmp_path / "trajectory_fused.tum", table, fmt="%.9f")
    np.savetxt(tmp_path / "trajectory_imu_only.tum", table[:10], fmt="%.9f")
    return tmp_path


def test_kitti_and_euroc_read_back_as_the_tum_poses(folder: Path) -> None:
    tum = file_interface.read_tum_trajectory_file(str(folder / "trajectory_fused.tum"))
    kitti_files = convert_trajectories(folder, OutputFormat.kitti)
    euroc_files = convert_trajectories(folder, OutputFormat.euroc)
    assert [p.name for p in kitti_files] == [
        "trajectory_fused.kitti.txt",
        "trajectory_imu_only.kitti.txt",
    ]
    assert [p.name for p in euroc_files] == [
        "trajectory_fused.euroc.csv",
        "trajectory_imu_only.euroc.csv",
    ]
    kitti = file_interface.read_kitti_poses_file(str(folder / "trajectory_fused.kitti.txt"))
    euroc = file_interface.read_euroc_csv_trajectory(str(folder / "trajectory_fused.euroc.csv"))
    for other in (kitti, euroc):
        assert other.num_poses == tum.num_poses
        for a, b in zip(other.poses_se3, tum.poses_se3, strict=True):
            np.testing.assert_allclose(a, b, rtol=0, atol=1e-9)
    np.testing.assert_allclose(
        euroc.timestamps, tum.timestamps, rtol=0, atol=1e-6
    )  # float s at 1.7e9
    assert convert_trajectories(folder, OutputFormat.tum) == []


def test_a_broken_tum_file_names_itself(folder: Path) -> None:
    (folder / "trajectory_bad.tum").write_text("1 2 3\n")
    with pytest.raises(InputError, match=r"trajectory_bad\.tum: 3 columns"):
        convert_trajectories(folder, OutputFormat.kitti)

"""recording.rrd checked with rerun's own tooling: ``rerun rrd verify``, ``rrd print``, reader."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
from pathlib import Path

import pytest
from rerun.chunk import RrdReader

from .conftest import Run

EXPECTED_NAVIGATION = {
    "/world",
    "/world/body",
    "/world/body/cam0",
    "/world/body/cam0/image",
    "/world/body/cam0/image/laser",
    "/world/body/laser",
    "/world/body/laser/scan",
    "/world/trajectories/gt",
    "/world/trajectories/fused",
    "/world/trajectories/fused/uncertainty",
    "/world/trajectories/imu_only",
    "/world/map",
    "/metrics/position_error/fused",
    "/metrics/nees",
}


def rerun_cli() -> str:
    exe = shutil.which("rerun") or str(Path(os.sys.executable).parent / "rerun")
    if not Path(exe).is_file():
        pytest.skip("the rerun command of rerun-sdk is not on PATH")
    return exe


def rerun_cmd(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "RERUN_ANALYTICS": "0"}
    return subprocess.run(
        [rerun_cli(), *args], capture_output=True, text=True, timeout=120, env=env, check=False
    )


def check_recording(path: Path, expected: set[str]) -> None:
    """Shared by the demo test: verify, print, read back; expected entities and timeline."""
    verify = rerun_cmd("rrd", "verify", str(path))
    assert verify.returncode == 0, verify.stderr
    printed = rerun_cmd("rrd", "print", str(path))
    assert printed.returncode == 0, printed.stderr
    for entity in ("/world/body/cam0", "/world/body/laser/scan"):
        assert entity in printed.stdout
    reader = RrdReader(path)
    assert len(reader.recordings()) == 1 and len(reader.blueprints()) == 1
    schema = reader.store().schema()
    paths = set(schema.entity_paths())
    assert expected <= paths, expected - paths
    assert [str(c) for c in schema.index_columns()] == ["Index(timeline:time)"]


def test_recording_has_the_frame_tree_and_one_timeline(handmade: Run) -> None:
    check_recording(handmade.out_dir / "recording.rrd", EXPECTED_NAVIGATION)


def rows(path: Path) -> dict[str, int]:
    """Rows per entity (temporal data) from the store's summary."""
    counts: dict[str, int] = {}
    for line in str(RrdReader(path).store().summary()).splitlines():
        m = re.match(r"(\S+) rows=(\d+) static=False", line)
        if m:
            counts[m.group(1)] = counts.get(m.group(1), 0) + int(m.group(2))
    return counts


def test_laser_points_on_the_images(handmade: Run) -> None:
    """Images at 2 Hz over 2 s, each with the points of the scan0 scan nearest in time (the
    first image's comes after it); scans at 10 Hz; poses and scalar series column-wise."""
    n = rows(handmade.out_dir / "recording.rrd")
    assert n["/world/body/cam0/image"] == 4
    assert n["/world/body/cam0/image/laser"] == 4
    assert n["/world/body/laser/scan"] == 20
    assert n["/world/body"] == 400
    assert n["/metrics/position_error/fused"] == 40


def test_position_ellipsoids_follow_the_covariance() -> None:
    """A body-frame σ of (0.1, 0.2, 0.3) m on a body yawed by 90° gives 3σ half sizes along
    the world axes the body axes point to, and no ellipsoid for a covariance that is NaN."""
    import numpy as np
    from hybridnav.reports.rerun_log import position_ellipsoids
    from scipy.spatial.transform import Rotation

    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("z", 90, degrees=True).as_matrix()
    T[:3, 3] = (1.0, 2.0, 3.0)
    P = np.diag([1e-4, 1e-4, 1e-4, 0.01, 0.04, 0.09])
    centres, half, quats = position_ellipsoids(np.stack([T, T]), np.stack([P, P * np.nan]))
    assert centres.tolist() == [[1.0, 2.0, 3.0]]
    axes = Rotation.from_quat(quats[0]).as_matrix()
    extent = np.abs(axes) @ half[0]  # the ellipsoid's half extent along world x, y, z
    np.testing.assert_allclose(extent, [0.6, 0.3, 0.9], atol=1e-9)

"""The real cartographer backpack bag: the vertical laser accumulated into a 3D cloud.

The fuse stage runs on ``b0-short.bag`` with IMU + horizontal laser, and ground factors
from the vertical laser (the bag has no camera), then the map stage accumulates only the
vertical laser
(``vertical_laser_2d`` = scan1, placed by ``backpack_2d.urdf``) along that
trajectory.  A person walks through a hall of the Deutsches Museum for 10 s, so
the vertical scans sweep the walls, the ceiling and the floor beside the path.

Measured here (2026-12-15): vertical extent (1st–99th percentile of z) 6.4 m, the
largest plane a vertical wall with 66 % of the points within ±10 cm of it lying within
±3 cm; the fused height 0.19 m lower after 9.5 s.  With the ground factor switched off
(the horizontal laser sees no height) the trajectory sinks 1.17 m and the wall's share
is 53 %; before the ground factor existed, 44–47 %.  The fused trajectory starts moving
with a few degrees of roll, which tilts the cloud; the thresholds below are those a
correct accumulation meets despite that, and that a broken one fails.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from hybridnav.datasets.open import open_dataset
from hybridnav.datasets.topics import BagOptions
from hybridnav.stages.contract import StageContext
from hybridnav.stages.fuse import STAGE as FUSE
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.map import STAGE as MAP
from hybridnav.stages.map import MapConfig
from hybridnav.stages.map.cloud import read_ply

pytestmark = [pytest.mark.real, pytest.mark.slow]

FOLDER = Path(__file__).resolve().parents[3] / ".." / "shared" / "data" / "real"
BACKPACK = FOLDER / "cartographer-backpack-2d"

PLANE_THRESHOLD_M = 0.05
"""RANSAC inlier distance: about twice the UTM-30LX's ±3 cm range accuracy, so a wall's
points are inliers despite the range noise."""
BAND_M = 0.10
CRISP_M = 0.03
MIN_CRISP_FRACTION = 0.38
"""Of the points within ±10 cm of the largest plane, the share within ±3 cm.  Points
spread evenly over the ±10 cm band (a plane smeared by a wrong placement: the vertical
laser mounted as the horizontal one, scans not de-skewed) give 0.30; a crisp wall with
1.5 cm noise gives 0.95.  The bag's fused trajectory leaves 0.66, and 0.53 without the
ground factor (module doc)."""
MIN_EXTENT_M = 3.0
"""The hall's floor and ceiling are both in view: more than a storey between them."""
MAX_EXTENT_M = 10.0
"""Even with a vertical drift (1.2 m in 9.5 s without the ground factor) the cloud stays
within a hall's height; a laser placed upside down or a runaway trajectory goes far beyond."""
MAX_HEIGHT_DRIFT_M = 0.5
"""The fused height after the walk (flat floor): 0.19 m off with the ground factor, 1.17 m
without it."""


def planes(points: np.ndarray, count: int) -> list[tuple[np.ndarray, float, np.ndarray]]:
    """The ``count`` largest planes found one after the other: (normal, offset, inlier mask)."""
    o3d.utility.random.seed(0)
    remaining = np.arange(len(points))
    found = []
    for _ in range(count):
        pc = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(points[remaining]))
        model, inliers = pc.segment_plane(PLANE_THRESHOLD_M, 3, 2000)
        mask = np.zeros(len(points), bool)
        mask[remaining[inliers]] = True
        found.append((np.asarray(model[:3]), float(model[3]), mask))
        remaining = np.setdiff1d(remaining, remaining[inliers])
    return found


@pytest.fixture(scope="module")
def mapped(tmp_path_factory: pytest.TempPathFactory) -> tuple[np.ndarray, np.ndarray, dict]:
    """The vertical laser's cloud, the heights of the fused trajectory, fuse_metrics."""
    bag = BACKPACK / "b0-short.bag"
    if not bag.is_file():
        pytest.skip(f"real recordings not found at {BACKPACK.resolve()}")
    ds = open_dataset(bag, BagOptions(extrinsics=BACKPACK / "backpack_2d.urdf"))
    out = tmp_path_factory.mktemp("backpack-map")
    FUSE.run(StageContext(dataset=ds, out_dir=out, work_dir=out, config=FuseConfig()))
    work = out / "map"
    work.mkdir()
    ctx = StageContext(
        dataset=ds,
        out_dir=out,
        work_dir=work,
        config=MapConfig(lasers=("scan1",), voxel_size_m=0.05),
    )
    MAP.run(ctx)
    assert any("no camera" in n for n in ctx.notes)
    metrics = json.loads((work / "map_metrics.json").read_text())
    assert metrics["lasers"]["scan1"]["scans"] == 385
    assert metrics["colored_points"] == 0
    z = np.loadtxt(out / "trajectory_fused_dense.tum", comments="#")[:, 3]
    fused = json.loads((out / "fuse_metrics.json").read_text())
    return read_ply(work / "map.ply").points_W, z, fused


@pytest.fixture(scope="module")
def vertical_cloud(mapped: tuple[np.ndarray, np.ndarray, dict]) -> np.ndarray:
    return mapped[0]


def test_the_cloud_spans_floor_to_ceiling(mapped: tuple[np.ndarray, np.ndarray, dict]) -> None:
    """Tall, and reaching well above and below the walker (a horizontal 2D laser's cloud,
    smeared by the same vertical drift, spans 3.3 m but stays within 0.6 m of its path)."""
    points, z_path, _ = mapped
    lo, hi = np.percentile(points[:, 2], [1, 99])
    assert MIN_EXTENT_M < hi - lo < MAX_EXTENT_M
    assert hi > z_path.max() + 2.0
    assert lo < z_path.min() - 0.5
    assert len(points) > 20_000


def test_the_largest_plane_is_flat(vertical_cloud: np.ndarray) -> None:
    normal, offset, inliers = planes(vertical_cloud, 1)[0]
    assert np.count_nonzero(inliers) > 0.05 * len(vertical_cloud)
    # A wall (normal horizontal) or the floor/ceiling (normal vertical), within 10°.
    tilt = np.degrees(np.arcsin(min(1.0, abs(normal[2]))))
    assert tilt < 10.0 or tilt > 80.0
    d = np.abs(vertical_cloud @ normal + offset)
    band = d < BAND_M
    assert np.mean(d[band] < CRISP_M) > MIN_CRISP_FRACTION


def test_walls_and_a_ceiling_among_the_largest_planes(vertical_cloud: np.ndarray) -> None:
    """A 3D room, not a 2D slice: vertical walls and a horizontal ceiling above the walker."""
    found = planes(vertical_cloud, 4)
    walls = [n for n, _, _ in found if abs(n[2]) < np.sin(np.radians(10))]
    ceilings = [
        (n, m)
        for n, _, m in found
        if abs(n[2]) > np.cos(np.radians(10)) and np.median(vertical_cloud[m, 2]) > 2.0
    ]
    assert len(walls) >= 1 and len(ceilings) >= 1


def test_ground_factors_hold_the_height(mapped: tuple[np.ndarray, np.ndarray, dict]) -> None:
    """The vertical laser's floor line keeps the walker at one height on the museum's flat
    floor, which the horizontal laser and the IMU alone do not (module doc)."""
    _, z_path, fused = mapped
    assert fused["factors"]["ground"] >= 15
    assert abs(z_path[-1] - z_path[0]) < MAX_HEIGHT_DRIFT_M
    assert np.ptp(z_path) < MAX_HEIGHT_DRIFT_M

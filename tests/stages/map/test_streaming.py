"""The streaming parts of the map stage: voxel hash, per-tile outlier filter, PLY assembly."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import open3d as o3d
import pytest
from hybridnav.datasets.progress import no_progress
from hybridnav.stages.map.cloud import MapCloud, PlyStream, read_ply, write_ply
from hybridnav.stages.map.stream import Slabs, split_outliers
from hybridnav.stages.map.voxels import VoxelHash, pack, unpack, voxel_index

VOXEL = 0.1
SCAN_HZ = 40.0
BEAMS = 540


def scans(duration_s: float, walls, rng: np.random.Generator):
    """Blocks of 2 s of laser returns (40 Hz, 540 beams) on fixed walls near the vehicle:
    ``walls(t, n)`` gives n points on the walls within sight of the body at times t."""
    for t0 in np.arange(0.0, duration_s, 2.0):
        t = np.repeat(np.arange(t0, min(t0 + 2.0, duration_s), 1 / SCAN_HZ), BEAMS)
        yield walls(t, rng), t


def loop(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """A square block (240 m around) driven at 5 m/s, a lap in 48 s, between walls 8 m
    either side, 3 m high, seen within ±15 m along the street.  The walls lie in the
    middle of a voxel layer: a wall that clipped the corners of voxels would reach ever
    more of them as beams add up, which is the data's growth, not the structure's."""
    f = (t * 5.0 + rng.uniform(-15, 15, len(t))) / 240.0 % 1.0
    half = np.where(rng.random(len(t)) < 0.5, 22.05, 38.05)
    side, along = np.divmod(4.0 * f, 1.0)
    a = -half + 2.0 * half * along
    x = np.select([side == 0, side == 1, side == 2], [a, half, -a], -half)
    y = np.select([side == 0, side == 1, side == 2], [-half, a, half], -a)
    return np.column_stack([x, y, rng.uniform(0, 3, len(t))])


def straight(t: np.ndarray, rng: np.random.Generator) -> np.ndarray:
    """New streets: 10 m/s along x between walls at y = ±8 m, seen within ±15 m."""
    x = 10.0 * t + rng.uniform(-15, 15, len(t))
    y = np.where(rng.random(len(t)) < 0.5, 8.0, -8.0) + rng.normal(0, 0.01, len(t))
    return np.column_stack([x, y, rng.uniform(0, 3, len(t))])


def fill(duration_s: float, walls, spill: Path | None) -> VoxelHash:
    voxels = VoxelHash(VOXEL, 25.6, 20.0, spill)
    for pts, t in scans(duration_s, walls, np.random.default_rng(0)):
        voxels.add(pts, t)
    return voxels


def test_keys_round_trip() -> None:
    rng = np.random.default_rng(1)
    index = rng.integers(-(2**20), 2**20, (1000, 3))
    assert np.array_equal(unpack(pack(index)), index)
    assert np.array_equal(voxel_index(np.array([[-0.05, 0.05, 0.19]]), VOXEL), [[-1, 0, 1]])


def test_voxel_means_are_exact_whatever_the_blocks() -> None:
    """Sums per voxel give the mean of all its beams, however the beams were split."""
    rng = np.random.default_rng(2)
    pts = rng.uniform(0, 3, (20_000, 3))
    t = rng.uniform(0, 10, len(pts))
    whole, parts = VoxelHash(VOXEL, 1.0, 1e9, None), VoxelHash(VOXEL, 1.0, 1e9, None)
    whole.add(pts, t)
    for sel in np.array_split(np.arange(len(pts)), 7):
        parts.add(pts[sel], t[sel])
    key = pack(voxel_index(pts, VOXEL))
    uniq, inv = np.unique(key, return_inverse=True)
    mean_x = np.bincount(inv, pts[:, 0]) / np.bincount(inv)
    for h in (whole, parts):
        tiles = [tile for _, tile in h.tiles()]
        keys = np.concatenate([tile.keys for tile in tiles])
        means = np.concatenate([tile.means()[0] for tile in tiles])
        order = np.argsort(keys)
        assert np.array_equal(keys[order], uniq)
        np.testing.assert_allclose(means[order, 0], mean_x, atol=1e-12)


@pytest.mark.slow
def test_fixed_area_loop_does_not_grow_with_duration(tmp_path: Path) -> None:
    """Four laps of the same block hold the voxels of one lap, in memory and in all."""
    one = fill(48.0, loop, tmp_path / "one")
    four = fill(192.0, loop, tmp_path / "four")
    assert len(four) <= 1.01 * len(one)
    assert four.peak_voxels <= 1.1 * one.peak_voxels


@pytest.mark.slow
def test_new_streets_stay_bounded_in_memory(tmp_path: Path) -> None:
    """Driving on, the map grows with the distance, the voxels in memory do not: idle tiles
    are on disk (without spilling they would grow with the map)."""
    short = fill(30.0, straight, tmp_path / "short")
    long = fill(120.0, straight, tmp_path / "long")
    assert len(long) > 3 * len(short)
    assert long.peak_voxels <= 1.2 * short.peak_voxels
    kept = fill(120.0, straight, None)
    assert kept.peak_voxels > 3 * long.peak_voxels
    assert len(kept) == len(long)


def test_tile_filter_is_open3ds_filter(tmp_path: Path) -> None:
    """The per-tile statistical filter (halo from the neighbour tiles) keeps exactly the
    points open3d's whole-cloud filter keeps, on a cloud spread over many tiles."""
    rng = np.random.default_rng(3)
    surface = np.column_stack(
        [rng.uniform(0, 60, 60_000), rng.uniform(0, 60, 60_000), rng.normal(0, 0.02, 60_000)]
    )
    stray = rng.uniform([0, 0, 0.5], [60, 60, 3], (300, 3))
    pts = np.concatenate([surface, stray])
    voxels = VoxelHash(0.01, 10.0, 1e9, None)  # 1 cm: every point its own voxel
    voxels.add(pts, np.zeros(len(pts)))
    slabs = Slabs(tmp_path / "slabs", 10.0)
    stats = split_outliers(voxels, slabs, 20, no_progress)
    rows = np.concatenate([slabs.read(k) for k in sorted(slabs.indices)])
    threshold = stats.threshold(2.0)
    keep_tiles = {tuple(p) for p in rows[(rows[:, 4] > 0) & (rows[:, 4] < threshold), :3]}
    means = rows[:, :3]
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(means))
    _, kept = cloud.remove_statistical_outlier(20, 2.0)
    keep_o3d = {tuple(p) for p in means[np.asarray(kept)]}
    assert len(keep_o3d) < len(means) - 250  # the strays go
    assert keep_tiles == keep_o3d


def test_streamed_ply_is_write_ply(tmp_path: Path) -> None:
    """``PlyStream`` in parts writes the bytes ``write_ply`` writes for the whole cloud."""
    rng = np.random.default_rng(4)
    n = 1000
    cloud = MapCloud(
        rng.normal(size=(n, 3)), rng.integers(0, 256, (n, 3)).astype(np.uint8), rng.random(n) > 0.5
    )
    write_ply(tmp_path / "whole.ply", cloud)
    stream = PlyStream(tmp_path / "parts.ply")
    for sel in np.array_split(np.arange(n), 3):
        stream.write(MapCloud(cloud.points_W[sel], cloud.rgb[sel], cloud.colored[sel]))
    stream.close()
    whole = (tmp_path / "whole.ply").read_bytes()
    parts = (tmp_path / "parts.ply").read_bytes()
    body = whole.index(b"end_header\n") + 11
    assert parts[parts.index(b"end_header\n") + 11 :] == whole[body:]
    back = read_ply(tmp_path / "parts.ply")
    np.testing.assert_array_equal(back.points_W, cloud.points_W)
    np.testing.assert_array_equal(back.rgb, cloud.rgb)
    np.testing.assert_array_equal(back.colored, cloud.colored)
    assert not (tmp_path / "parts.ply.body").exists()

"""The lane scenes (tunnels, hallway): the laser sees nothing along the lane, the drive
stays inside it, and the options are checked and recorded.

The checks cast rays into the scene's triangles (what ``world.ply`` holds), not into
the layout code that placed them.
"""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
from hybridnav.datasets.errors import ConfigError
from hybridnav.datasets.native import open_native
from hybridnav.datasets.simulate.lane_layouts import SHAPES
from hybridnav.datasets.simulate.navigation import simulate_navigation
from hybridnav.datasets.simulate.navigation_options import LANE_SCENES, navigation_config
from hybridnav.datasets.simulate.route import plan_drive
from hybridnav.datasets.simulate.scene import LaneFeatures, build_scene
from scipy.spatial import cKDTree

DRIVE_S = 90.0
LASER_HEIGHT = 1.26
LASER_RANGE = 30.0


def _drive(kind: str, features: str, seed: int = 5):
    rng = np.random.default_rng(seed)
    scene = build_scene(kind, rng, DRIVE_S, LaneFeatures(features, 40.0))
    return scene, plan_drive(scene.roads, DRIVE_S, rng)


def _horizontal_ranges(scene, p: np.ndarray, yaw: float, angles: np.ndarray) -> np.ndarray:
    """Ranges of horizontal rays from ``p`` at ``angles`` from the heading ``yaw``."""
    return _cast(scene, p, yaw, angles)[0]


def _cast(scene, p: np.ndarray, yaw: float, angles: np.ndarray) -> tuple[np.ndarray, ...]:
    """Ranges and hit points of horizontal rays from ``p`` at ``angles`` from ``yaw``."""
    d = np.column_stack([np.cos(yaw + angles), np.sin(yaw + angles), np.zeros_like(angles)])
    rays = np.column_stack([np.tile(p, (len(angles), 1)), d]).astype(np.float32)
    t = scene.raycaster.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(float)
    return t, p + t[:, None] * d


def _off_centre(scene, points: np.ndarray) -> np.ndarray:
    """Horizontal distance of points from the lane's centre line (its 0.5 m samples
    interpolated every 5 cm); NaN beyond the drivable lane's ends (where the line stops)."""
    centre = scene.roads.centre
    fine = np.arange(0.0, len(centre) - 1 + 1e-9, 0.1)
    dense = np.column_stack([np.interp(fine, np.arange(len(centre)), c) for c in centre.T])
    distance, index = cKDTree(dense).query(points[:, :2])
    ends = (index == 0) | (index == len(dense) - 1)
    return np.where(ends, np.nan, distance)


def test_scene_names_agree():
    assert set(SHAPES) == set(LANE_SCENES)


@pytest.mark.parametrize("kind", LANE_SCENES)
@pytest.mark.parametrize("features", ["none", "lamps"])
def test_the_laser_sees_only_the_side_walls(kind, features):
    """From every point of the drive, horizontal rays at the laser's height within the
    laser's range hit only the two walls: a ray's range is the wall distance along it."""
    scene, traj = _drive(kind, features)
    kin = traj.kinematics(np.arange(0.0, DRIVE_S, 10.0))
    angles = np.radians(np.arange(-135.0, 135.1, 5.0))
    half = SHAPES[kind].half_width
    for p, R in zip(kin.p_W_B, kin.R_W_B, strict=True):
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        t, hits = _cast(scene, np.array([p[0], p[1], LASER_HEIGHT]), yaw, angles)
        ahead = t[np.abs(angles) < np.radians(2.0)]
        assert np.all(ahead > LASER_RANGE), "something ahead on the axis"
        seen = t < LASER_RANGE
        assert seen.sum() > 20
        off = _off_centre(scene, hits[seen])
        np.testing.assert_allclose(off[np.isfinite(off)], half, atol=0.01)


def test_niches_are_seen_by_the_laser():
    scene, traj = _drive("tunnel", "niches")
    kin = traj.kinematics(np.arange(0.0, DRIVE_S, 2.0))
    angles = np.radians(np.arange(-135.0, 135.1, 0.5))
    deep = 0
    for p, R in zip(kin.p_W_B, kin.R_W_B, strict=True):
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        t, hits = _cast(scene, np.array([p[0], p[1], LASER_HEIGHT]), yaw, angles)
        seen = t < LASER_RANGE
        deep += int(np.any(_off_centre(scene, hits[seen]) > 5.0 + 0.2))
    assert deep > 0.5 * len(kin.t), "niches 40 m apart: one is within the laser's 30 m"


@pytest.mark.parametrize("kind", LANE_SCENES)
def test_the_drive_starts_at_rest_and_keeps_to_its_lane(kind):
    scene, traj = _drive(kind, "none", seed=11)
    shape = SHAPES[kind]
    t = np.arange(0.0, DRIVE_S, 0.05)
    kin = traj.kinematics(t)
    speed = np.linalg.norm(kin.v_W_B, axis=1)
    assert np.all(speed[t < 1.9] < 1e-9)
    assert shape.cruise_speed[0] * 0.9 < speed.max() <= shape.cruise_speed[1] + 1e-6
    # Distance to the nearest wall, from rays across the heading at body height.
    off = _off_centre(scene, kin.p_W_B[t > 5.0])
    assert np.all(off < shape.weave_m + 0.01)
    for p, R in zip(kin.p_W_B[::100], kin.R_W_B[::100], strict=True):
        yaw = float(np.arctan2(R[1, 0], R[0, 0]))
        left, right = _horizontal_ranges(scene, p, yaw, np.array([np.pi / 2, -np.pi / 2]))
        assert min(left, right) > shape.half_width - shape.weave_m - 0.05


def test_options_are_checked():
    with pytest.raises(ConfigError, match="--lane-features"):
        navigation_config(scene="urban", lane_features="niches")
    with pytest.raises(ConfigError, match="--feature-spacing"):
        navigation_config(scene="corridor", feature_spacing_m=20.0)
    with pytest.raises(ConfigError, match="underground"):
        navigation_config(scene="tunnel", gnss=True)
    with pytest.raises(ConfigError, match="unknown lane features"):
        navigation_config(scene="tunnel", lane_features="trees")


def test_dataset_yaml_records_the_scene(tmp_path):
    config = navigation_config(
        scene="curved_tunnel", lane_features="niches", duration_s=0.5, camera_rate_hz=0.0
    )
    ds = open_native(simulate_navigation(config, tmp_path / "lane"))
    assert ds.info.notes["scene"] == "curved_tunnel"
    assert ds.info.notes["lane_features"] == "niches"
    assert ds.info.notes["feature_spacing_m"] == 50.0
    grid = navigation_config(scene="corridor", duration_s=0.5, camera_rate_hz=0.0)
    notes = open_native(simulate_navigation(grid, tmp_path / "grid")).info.notes
    assert "lane_features" not in notes and notes["scene"] == "corridor"

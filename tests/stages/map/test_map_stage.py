"""The map stage on a scene with known coloured surfaces, along the true trajectory."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from hybridnav.datasets.geometry import invert_T, make_T, quat_xyzw_to_wxyz
from hybridnav.datasets.groundtruth import StateTrajectory
from hybridnav.datasets.native import open_native
from hybridnav.datasets.native_writer import GroundTruthWriter
from hybridnav.datasets.simulate.raycast import cast
from hybridnav.stages.contract import StageContext
from hybridnav.stages.map import STAGE, MapConfig
from hybridnav.stages.map.cloud import mesh_distance, read_ply
from hybridnav.stages.map.colorize import normalised_bounds, project, zbuffer
from hybridnav.stages.map.colorize import visible as visible_mask
from scipy.spatial.transform import Rotation

from .conftest import (
    COLORS_RGB,
    DURATION_S,
    RANGE_SIGMA,
    Scene,
    body_pose,
    raycasting_scene,
    surface_names,
)

COLOR_TOLERANCE = 60
"""Largest per-channel difference (of 255) between a point's colour and its surface's: the
rendered images are blurred and noisy, and a point's pixel may straddle an edge."""


SCENE_VOXEL_M = 0.05
"""Voxels of half the default size: the test scene's pillar is only 50 cm wide."""


def run_map(scene_root: Path, out_dir: Path, work: Path, **config: object) -> dict:
    """Run the map stage as the runner would (outputs into ``work``) and read its metrics."""
    work.mkdir(parents=True, exist_ok=True)
    config.setdefault("voxel_size_m", SCENE_VOXEL_M)
    ctx = StageContext(
        dataset=open_native(scene_root),
        out_dir=out_dir,
        work_dir=work,
        config=MapConfig(**config),
    )
    STAGE.run(ctx)
    return json.loads((work / "map_metrics.json").read_text())


def color_errors(work: Path, scene: Scene) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Surface name, colour error and coloured mask of every map point."""
    cloud = read_ply(work / "map.ply")
    names = np.array(surface_names(cloud.points_W, scene.world_ply))
    truth = np.array([COLORS_RGB[n] for n in names])
    err = np.abs(cloud.rgb.astype(int) - truth).max(axis=1)
    return names, err, cloud.colored


@pytest.fixture(scope="module")
def default_map(color_scene: Scene, tmp_path_factory: pytest.TempPathFactory) -> Path:
    work = tmp_path_factory.mktemp("map-default")
    run_map(color_scene.root, color_scene.out_dir, work)
    return work


def test_map_lies_on_the_true_surfaces(color_scene: Scene, default_map: Path) -> None:
    metrics = json.loads((default_map / "map_metrics.json").read_text())
    cloud = read_ply(default_map / "map.ply")
    assert metrics["points"] == len(cloud.points_W) > 10_000
    d = mesh_distance(color_scene.world_ply)(cloud.points_W)
    dist = metrics["distance_to_world"]
    assert dist["mean_m"] == pytest.approx(float(np.mean(d)), rel=1e-6)
    assert dist["p95_m"] == pytest.approx(float(np.percentile(d, 95)), rel=1e-6)
    # Voxel averaging brings the mean below the single-beam mean |N(0, σ)| = 0.8 σ.
    assert dist["mean_m"] <= 1.5 * RANGE_SIGMA
    assert dist["p95_m"] <= 3.0 * RANGE_SIGMA
    assert sum(dist["histogram"]["counts"]) == len(cloud.points_W)
    # Both lasers contributed: the vertical one gives the floor and the wall heights.
    assert set(metrics["lasers"]) == {"scan0", "scan1"}
    assert metrics["extent_m"][2] > 3.5


def test_colours_are_those_of_the_surfaces(color_scene: Scene, default_map: Path) -> None:
    names, err, colored = color_errors(default_map, color_scene)
    for name in ("red", "green", "blue", "pillar", "crate", "floor"):
        on = names == name
        assert np.count_nonzero(colored & on) > 50, name
    wrong = colored & (err > COLOR_TOLERANCE)
    assert np.count_nonzero(wrong) <= 0.02 * np.count_nonzero(colored)
    assert np.mean(colored) > 0.5


def test_occluded_points_stay_uncoloured(color_scene: Scene, default_map: Path, tmp_path: Path):
    """Without the z-buffer test, the walls behind the crate and the pillar take their colour."""
    _, err, colored = color_errors(default_map, color_scene)
    wrong_with = np.count_nonzero(colored & (err > COLOR_TOLERANCE))
    run_map(color_scene.root, color_scene.out_dir, tmp_path, depth_tolerance_rel=1e6)
    _, err_off, colored_off = color_errors(tmp_path, color_scene)
    wrong_without = np.count_nonzero(colored_off & (err_off > COLOR_TOLERANCE))
    assert wrong_without >= 2 * wrong_with + 100


def test_deskewing_matters(color_scene: Scene, default_map: Path, tmp_path: Path) -> None:
    """The same scans treated as instantaneous (time_increment 0) land off the end wall.

    One scan lasts 50 ms, in which the vehicle moves 10 cm towards the end wall (across it:
    along the side walls the skew slides points along the surface and does not show).
    """
    skewed = tmp_path / "skewed"
    shutil.copytree(color_scene.root, skewed)
    for name in ("scan0", "scan1"):
        path = skewed / name / "sensor.yaml"
        cfg = yaml.safe_load(path.read_text())
        cfg["time_increment"] = 0.0
        path.write_text(yaml.safe_dump(cfg))
    run_map(skewed, color_scene.out_dir, tmp_path / "work", color=False)

    def end_wall_mean(work: Path) -> float:
        points = read_ply(work / "map.ply").points_W
        on_wall = np.array(surface_names(points, color_scene.world_ply)) == "blue"
        return float(np.mean(mesh_distance(color_scene.world_ply)(points[on_wall])))

    good, bad = end_wall_mean(default_map), end_wall_mean(tmp_path / "work")
    assert good <= 1.5 * RANGE_SIGMA
    assert bad > 2.0 * good


def test_outputs_are_byte_identical(color_scene: Scene, default_map: Path, tmp_path: Path):
    run_map(color_scene.root, color_scene.out_dir, tmp_path)
    for name in STAGE.outputs:
        assert (tmp_path / name).read_bytes() == (default_map / name).read_bytes(), name


def test_zbuffer_visibility_against_ray_casting(color_scene: Scene, default_map: Path) -> None:
    """The z-buffer of the map's own points against the true visibility (ray cast to the mesh).

    A point is truly visible when the ray from the camera reaches it (first hit no nearer
    than the point minus 10 cm).  The test is conservative by design: it must call few
    truly visible points hidden (those stay uncoloured) and catch most truly hidden ones
    (those would take a wrong colour); occluders closer than 15 % in depth are out of reach.
    """
    ds = open_native(color_scene.root)
    cam = ds.cameras["cam0"]
    points = read_ply(default_map / "map.ply").points_W
    config = MapConfig(voxel_size_m=SCENE_VOXEL_M)
    scene = raycasting_scene()
    hidden_caught, hidden, visible_lost, visible = 0, 0, 0, 0
    for t in (1.0, 2.0, 3.0):
        R, p = body_pose(t)
        T_W_C = make_T(R.as_matrix()[0], p[0]) @ np.asarray(cam.T_BS)
        proj = project(
            cam, normalised_bounds(cam), invert_T(T_W_C), points.astype(np.float32), 25.0
        )
        zbuf = zbuffer(proj, cam.resolution[::-1], cam.intrinsics[0], SCENE_VOXEL_M, config)
        seen = visible_mask(proj, zbuf, config)
        ray = points[proj.index] - T_W_C[:3, 3]
        dist = np.linalg.norm(ray, axis=1)
        truth = cast(scene, T_W_C[:3, 3][None, :], ray / dist[:, None]).t_hit >= dist - 0.1
        hidden += np.count_nonzero(~truth)
        hidden_caught += np.count_nonzero(~truth & ~seen)
        visible += np.count_nonzero(truth)
        visible_lost += np.count_nonzero(truth & ~seen)
    assert hidden > 500 and visible > 10_000
    assert hidden_caught >= 0.6 * hidden
    assert visible_lost <= 0.05 * visible


def test_aligned_distance_removes_a_frame_offset(
    color_scene: Scene, default_map: Path, tmp_path: Path
) -> None:
    """A trajectory that is the truth in a rotated and shifted frame (what a GNSS-denied
    estimate's unobservable heading and tilt do) builds a map off the true surfaces;
    after the trajectory's SE(3) alignment to the truth it lies on them again, as the map
    along the truth does."""
    root = tmp_path / "session"
    shutil.copytree(color_scene.root, root)
    t = np.arange(0.0, DURATION_S + 0.1, 0.005)
    R, p = body_pose(t)
    zeros = np.zeros((len(t), 3))
    states = StateTrajectory(
        np.round(t * 1e9).astype(np.int64), p, quat_xyzw_to_wxyz(R.as_quat()), zeros, zeros, zeros
    )
    GroundTruthWriter(root).write_states(states)
    offset = Rotation.from_euler("xyz", [0.5, -0.4, 2.0], degrees=True)
    shift = np.array([0.15, -0.1, 0.05])
    out = tmp_path / "out"
    out.mkdir()
    tb = np.arange(-0.1, DURATION_S + 0.2, 0.005)
    Rb, pb = body_pose(tb)
    q = (offset * Rb).as_quat()
    pw = offset.apply(pb) + shift
    (out / "trajectory_fused_dense.tum").write_text(
        "\n".join(
            f"{ti:.9f} " + " ".join(f"{v:.12g}" for v in (*pi, *qi))
            for ti, pi, qi in zip(tb, pw, q, strict=True)
        )
        + "\n"
    )
    metrics = run_map(root, out, tmp_path / "work", color=False)
    along_truth = json.loads((default_map / "map_metrics.json").read_text())["distance_to_world"]
    assert metrics["distance_to_world"]["mean_m"] > 5 * RANGE_SIGMA
    aligned = metrics["distance_to_world_aligned"]
    assert aligned["mean_m"] <= 1.5 * RANGE_SIGMA
    assert aligned["mean_m"] == pytest.approx(along_truth["mean_m"], abs=0.2 * RANGE_SIGMA)


def test_tiled_output_is_the_map_cut_into_tiles(color_scene: Scene, tmp_path: Path) -> None:
    """``tiled_output``: one PLY per tile and an index; together they are ``map.ply``, each
    tile's points inside its bounds, and the colours the same as in the single file."""
    scene = color_scene
    metrics = run_map(scene.root, scene.out_dir, tmp_path, tiled_output=True, tile_m=4.0)
    index = json.loads((tmp_path / "tiles" / "index.json").read_text())
    assert index["tile_m"] == pytest.approx(4.0)
    assert len(index["tiles"]) == metrics["tiles"] > 4
    whole = read_ply(tmp_path / "map.ply")
    parts = []
    for entry in index["tiles"]:
        tile = read_ply(tmp_path / "tiles" / entry["file"])
        assert len(tile.points_W) == entry["points"] > 0
        lo, hi = np.array(entry["min_xy_m"]), np.array(entry["max_xy_m"])
        assert np.all(tile.points_W[:, :2] >= lo - 1e-9) and np.all(tile.points_W[:, :2] < hi)
        parts.append(np.column_stack([tile.points_W, tile.rgb, tile.colored]))
    assert sum(e["points"] for e in index["tiles"]) == metrics["points"] == len(whole.points_W)
    joined = np.concatenate(parts)
    single = np.column_stack([whole.points_W, whole.rgb, whole.colored])
    order = lambda a: a[np.lexsort(a[:, :3].T)]  # noqa: E731
    np.testing.assert_array_equal(order(joined), order(single))

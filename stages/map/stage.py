"""The map stage: ``map.ply`` and ``map_metrics.json`` from a navigation session.

Reads the trajectory the fuse stage wrote (``trajectory_fused_dense.tum`` by
default), places every laser beam in the world at its own time, averages the
beams into voxels, drops statistical outliers, colours what the camera saw and,
when the dataset has the scene's surfaces (``groundtruth/world.ply``), measures
how far the map lies from them: as built, and after the SE(3) that lays the mapped
trajectory onto the truth (evo's ATE alignment).  A GNSS-denied estimate's frame
differs from the truth's by its unobservable drift (heading, and the tilt the
accelerometer bias leaves); the aligned figure is the map's shape error without
it, the map analogue of the aligned ATE.
"""

from __future__ import annotations

import json
from typing import Any

import numpy as np
from evo.core.geometry import umeyama_alignment
from hybridnav.datasets.calibration_file import read_calibration
from hybridnav.datasets.errors import ConfigError, DatasetError, StageError
from hybridnav.datasets.groundtruth import StateTrajectory
from hybridnav.datasets.pose_track import PoseTrack
from hybridnav.stages.contract import StageContext
from hybridnav.stages.map.accumulate import Accumulated, BeamFilter, accumulate
from hybridnav.stages.map.cloud import MapCloud, mesh_distance, remove_outliers, write_ply
from hybridnav.stages.map.colorize import ColorStats, colorize
from hybridnav.stages.map.config import MapConfig
from hybridnav.stages.map.extrinsics import laser_mounts

HISTOGRAM_BINS = 40
ALIGN_STEP_NS = 500_000_000
"""The mapped trajectory and the truth are compared every 0.5 s for the alignment (the
fuse stage's keyframe interval, at which its aligned ATE is computed)."""


def _mounts(ctx: StageContext, config: MapConfig) -> dict[str, np.ndarray]:
    ds = ctx.dataset
    names = config.lasers if config.lasers is not None else tuple(ds.lasers)
    unknown = [n for n in names if n not in ds.lasers]
    if unknown:
        raise ConfigError(
            "config",
            f"no laser {', '.join(unknown)} in {ds.root} (has {', '.join(ds.lasers)})",
            "map.lasers",
        )
    calibration = read_calibration(ctx.calibration) if ctx.calibration is not None else None
    mounts, notes = laser_mounts(ds, names, calibration)
    ctx.notes.extend(notes)
    if not mounts:
        raise DatasetError(ds.root, "no laser can be placed on the body: nothing to map")
    return mounts


def _number(x: float) -> float | None:
    return float(x) if np.isfinite(x) else None


def _distance_metrics(distances: np.ndarray, range_sigma: float) -> dict[str, Any]:
    mean = float(np.mean(distances))
    top = max(float(np.percentile(distances, 99.5)), 1e-6)
    counts, edges = np.histogram(np.minimum(distances, top), bins=HISTOGRAM_BINS, range=(0, top))
    return {
        "mean_m": mean,
        "median_m": float(np.median(distances)),
        "p95_m": float(np.percentile(distances, 95)),
        "max_m": float(np.max(distances)),
        "mean_over_range_sigma": _number(mean / range_sigma) if range_sigma > 0 else None,
        "histogram": {"edges_m": edges.tolist(), "counts": counts.tolist()},
    }


def _aligned_to_truth(
    points_W: np.ndarray, track: PoseTrack, truth: StateTrajectory
) -> np.ndarray | None:
    """The map moved by the SE(3) (Umeyama on positions, no scale, as evo aligns for the
    ATE) that best lays the mapped trajectory onto the truth; None without overlap."""
    t0, t1 = track.span_ns
    t = np.arange(max(t0, int(truth.t_ns[0])), min(t1, int(truth.t_ns[-1])) + 1, ALIGN_STEP_NS)
    if t.size < 3:
        return None
    _, p_est = track.at(t)
    R, shift, _ = umeyama_alignment(p_est.T, truth.poses_at(t)[:, :3, 3].T)
    return points_W @ R.T + shift


def _metrics(
    ctx: StageContext,
    config: MapConfig,
    acc: Accumulated,
    cloud: MapCloud,
    color: ColorStats | None,
    track: PoseTrack,
) -> dict[str, Any]:
    ds = ctx.dataset
    sigma = max((ds.lasers[n].range_sigma for n in acc.stats), default=0.0)
    metrics: dict[str, Any] = {
        "trajectory": config.trajectory_file,
        "voxel_size_m": config.voxel_size_m,
        "points": len(cloud.points_W),
        "points_before_outlier_filter": len(acc.points_W),
        "colored_points": int(np.count_nonzero(cloud.colored)),
        "colored_fraction": _number(np.mean(cloud.colored)) if len(cloud.colored) else None,
        "lasers": {n: vars(s) for n, s in acc.stats.items()},
        "range_sigma_m": sigma,
        "color": None if color is None else vars(color),
        "extent_m": (
            (cloud.points_W.max(axis=0) - cloud.points_W.min(axis=0)).tolist()
            if len(cloud.points_W)
            else None
        ),
        "distance_to_world": None,
        "distance_to_world_aligned": None,
    }
    gt = ds.ground_truth
    world = gt.world_ply if gt is not None else None
    if world is not None and len(cloud.points_W):
        distance = mesh_distance(world)
        metrics["distance_to_world"] = _distance_metrics(distance(cloud.points_W), sigma)
        aligned = None
        if gt is not None and gt.states is not None and len(gt.states) > 1:
            aligned = _aligned_to_truth(cloud.points_W, track, gt.states)
        if aligned is not None:
            metrics["distance_to_world_aligned"] = _distance_metrics(distance(aligned), sigma)
    return metrics


def _no_laser(ctx: StageContext, config: MapConfig) -> None:
    """A session without any laser (KITTI IMU + GPS): an empty map, said so in the metrics
    and the notes, so the report and recording of the navigation still get written."""
    why = "the dataset has no laser: nothing to map"
    ctx.notes.append(why)
    empty = MapCloud(np.zeros((0, 3)), np.zeros((0, 3), np.uint8), np.zeros(0, bool))
    write_ply(ctx.work_dir / "map.ply", empty)
    metrics = {
        "trajectory": config.trajectory_file,
        "voxel_size_m": config.voxel_size_m,
        "points": 0,
        "colored_points": 0,
        "colored_fraction": None,
        "no_map": why,
    }
    text = json.dumps(metrics, indent=2, allow_nan=False) + "\n"
    (ctx.work_dir / "map_metrics.json").write_text(text, encoding="utf-8")


def run(ctx: StageContext) -> None:
    """Build ``map.ply`` and ``map_metrics.json`` (see the module docstring)."""
    config = ctx.config
    if not isinstance(config, MapConfig):
        raise StageError(f"map stage given a {type(config).__name__}, not a MapConfig")
    ds = ctx.dataset
    if not ds.lasers and config.lasers is None:
        _no_laser(ctx, config)
        return
    track = PoseTrack.read_tum(ctx.out_dir / config.trajectory_file)
    mounts = _mounts(ctx, config)
    acc = accumulate(
        ds,
        mounts,
        track,
        config.voxel_size_m,
        config.chunk_scans,
        BeamFilter(
            config.min_range_m, np.radians(config.veil_min_angle_deg), config.veil_neighbors
        ),
        ctx.progress,
    )
    for name, st in acc.stats.items():
        if st.outside_trajectory:
            ctx.notes.append(f"{name}: {st.outside_trajectory} returns outside the trajectory")
    keep = remove_outliers(acc.points_W, config.outlier_neighbors, config.outlier_std_ratio)
    points, t_rel = acc.points_W[keep], acc.t_rel_s[keep]
    order = np.lexsort((points[:, 2], points[:, 1], points[:, 0], t_rel))
    points, t_rel = points[order], t_rel[order]
    rgb = np.tile(np.asarray(config.uncolored_rgb, np.uint8), (len(points), 1))
    colored = np.zeros(len(points), bool)
    stats: ColorStats | None = None
    if not config.color:
        ctx.notes.append("map colouring switched off")
    elif config.camera not in ds.cameras:
        ctx.notes.append(f"no camera {config.camera}: the map is uncoloured")
    else:
        t_ns = acc.t0_ns + np.round(t_rel * 1e9).astype(np.int64)
        cam_rgb, colored, stats = colorize(
            points,
            t_ns,
            ds.frames(config.camera),
            ds.cameras[config.camera],
            track,
            config,
            ctx.progress,
            ds.record_counts.get(config.camera, 0),
        )
        rgb[colored] = cam_rgb[colored]
    cloud = MapCloud(points, rgb, colored)
    write_ply(ctx.work_dir / "map.ply", cloud)
    metrics = _metrics(ctx, config, acc, cloud, stats, track)
    text = json.dumps(metrics, indent=2, allow_nan=False) + "\n"
    (ctx.work_dir / "map_metrics.json").write_text(text, encoding="utf-8")

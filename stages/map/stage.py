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
import math
import shutil
from collections.abc import Callable, Iterable, Iterator
from typing import Any

import numpy as np
from evo.core.geometry import umeyama_alignment
from hybridnav.datasets.calibration_file import read_calibration
from hybridnav.datasets.errors import ConfigError, DatasetError, StageError
from hybridnav.datasets.groundtruth import StateTrajectory
from hybridnav.datasets.pose_track import PoseTrack
from hybridnav.datasets.progress import Progress
from hybridnav.datasets.records import CameraFrame
from hybridnav.stages.contract import StageContext
from hybridnav.stages.map.accumulate import Accumulated, BeamFilter, accumulate
from hybridnav.stages.map.cloud import MapCloud, PlyStream, mesh_distance, write_ply
from hybridnav.stages.map.colorize import FrameColorizer
from hybridnav.stages.map.config import MapConfig
from hybridnav.stages.map.extrinsics import laser_mounts
from hybridnav.stages.map.stream import (
    TILES,
    MapSummary,
    MapWriter,
    Slabs,
    TileOutput,
    split_outliers,
)
from hybridnav.stages.map.voxels import VoxelHash

HISTOGRAM_BINS = 40
ALIGN_STEP_NS = 500_000_000
"""The mapped trajectory and the truth are compared every 0.5 s for the alignment (the
fuse stage's keyframe interval, at which its aligned ATE is computed)."""
SPILL = ".spill"
"""Folder (in the stage's work folder, removed at the end) of the tiles and slabs on disk."""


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


def _alignment(
    track: PoseTrack, truth: StateTrajectory
) -> Callable[[np.ndarray], np.ndarray] | None:
    """The SE(3) (Umeyama on positions, no scale, as evo aligns for the ATE) that best lays
    the mapped trajectory onto the truth, as a function of points; None without overlap."""
    t0, t1 = track.span_ns
    t = np.arange(max(t0, int(truth.t_ns[0])), min(t1, int(truth.t_ns[-1])) + 1, ALIGN_STEP_NS)
    if t.size < 3:
        return None
    _, p_est = track.at(t)
    R, shift, _ = umeyama_alignment(p_est.T, truth.poses_at(t)[:, :3, 3].T)
    return lambda points_W: points_W @ R.T + shift


def _metrics(
    ctx: StageContext,
    config: MapConfig,
    acc: Accumulated,
    summary: MapSummary,
) -> dict[str, Any]:
    ds = ctx.dataset
    sigma = max((ds.lasers[n].range_sigma for n in acc.stats), default=0.0)
    color = summary.color
    metrics: dict[str, Any] = {
        "trajectory": config.trajectory_file,
        "voxel_size_m": config.voxel_size_m,
        "points": summary.points,
        "points_before_outlier_filter": summary.before_filter,
        "colored_points": summary.colored,
        "colored_fraction": summary.colored / summary.points if summary.points else None,
        "lasers": {n: vars(s) for n, s in acc.stats.items()},
        "range_sigma_m": sigma,
        "color": None if color is None else vars(color),
        "extent_m": (summary.hi - summary.lo).tolist() if summary.points else None,
        "distance_to_world": None,
        "distance_to_world_aligned": None,
        "tiles": summary.tiles if config.tiled_output else None,
        "peak_voxels_in_memory": summary.peak_voxels,
        "peak_points_colouring_window": summary.peak_slab_points,
    }
    if summary.distances:
        distances = np.concatenate(summary.distances).astype(float)
        metrics["distance_to_world"] = _distance_metrics(distances, sigma)
    if summary.distances_aligned:
        aligned = np.concatenate(summary.distances_aligned).astype(float)
        metrics["distance_to_world_aligned"] = _distance_metrics(aligned, sigma)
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


def _writer(ctx: StageContext, config: MapConfig, acc: Accumulated, track: PoseTrack) -> MapWriter:
    """Pass 1 of ``stream`` run, and the writer of pass 2 set up (truth, tiles)."""
    slabs = Slabs(ctx.work_dir / SPILL / "slabs", config.slab_s)
    stats = split_outliers(acc.voxels, slabs, config.outlier_neighbors, ctx.progress)
    keep_all = stats.n + 1 <= config.outlier_neighbors
    threshold = math.inf if keep_all else stats.threshold(config.outlier_std_ratio)
    gt = ctx.dataset.ground_truth
    world = gt.world_ply if gt is not None else None
    distance = mesh_distance(world) if world is not None else None
    align = None
    if distance is not None and gt is not None and gt.states is not None and len(gt.states) > 1:
        align = _alignment(track, gt.states)
    tiles = TileOutput(ctx.work_dir / TILES, acc.voxels.tile_m) if config.tiled_output else None
    return MapWriter(
        config, acc.t0_ns, slabs, threshold, keep_all,
        PlyStream(ctx.work_dir / "map.ply"), tiles, distance, align,
    )  # fmt: skip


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
    voxels = VoxelHash(
        config.voxel_size_m, config.tile_m, config.tile_idle_s, ctx.work_dir / SPILL / "voxels"
    )
    acc = accumulate(
        ds,
        mounts,
        track,
        voxels,
        config.chunk_scans,
        BeamFilter(
            config.min_range_m, np.radians(config.veil_min_angle_deg), config.veil_neighbors
        ),
        ctx.progress,
    )
    for name, st in acc.stats.items():
        if st.outside_trajectory:
            ctx.notes.append(f"{name}: {st.outside_trajectory} returns outside the trajectory")
    writer = _writer(ctx, config, acc, track)
    if not config.color:
        ctx.notes.append("map colouring switched off")
    elif config.camera not in ds.cameras:
        ctx.notes.append(f"no camera {config.camera}: the map is uncoloured")
    else:
        colorizer = FrameColorizer(ds.cameras[config.camera], track, config)
        bar = ctx.progress(ds.record_counts.get(config.camera, 0), "map: colouring from the camera")
        writer.colour(_counted(ds.frames(config.camera), bar), colorizer, config.color_frame_stride)
        bar.close()
    summary = writer.close()
    summary.peak_voxels = acc.voxels.peak_voxels
    shutil.rmtree(ctx.work_dir / SPILL, ignore_errors=True)
    metrics = _metrics(ctx, config, acc, summary)
    text = json.dumps(metrics, indent=2, allow_nan=False) + "\n"
    (ctx.work_dir / "map_metrics.json").write_text(text, encoding="utf-8")


def _counted(frames: Iterable[CameraFrame], bar: Progress) -> Iterator[CameraFrame]:
    for frame in frames:
        bar.advance()
        yield frame

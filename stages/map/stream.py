"""The accumulated voxels made into the finished map, tile by tile and then slab by slab.

Two passes, each holding a bounded part of the map:

1. **Outliers, per tile.**  The statistical outlier filter (open3d's rule: a point goes
   when its mean distance to its ``k`` nearest neighbours exceeds the cloud's mean of
   that figure by ``std_ratio`` standard deviations) needs each point's neighbours and
   two numbers of the whole cloud.  Each tile's mean neighbour distances are computed
   with the points of the neighbouring tiles within ``HALO_M`` of it, so they are the
   ones of the whole cloud; the cloud's mean and deviation are summed as the tiles go.
   The tile's points, with that figure, are appended to time slabs on disk.
2. **Colour, per time slab.**  Camera frames come in time order; the slabs within the
   z-buffer window of the current frame are in memory (``FrameColorizer``); a slab
   that no later frame can colour or hide is filtered (the threshold is known by now),
   sorted by time then position (the order ``map.ply`` has always had), measured
   against the truth and appended to ``map.ply`` (``PlyStream``) and, when asked, to
   one PLY per tile.

Memory is one tile and its neighbours in pass 1 and the slabs of a few seconds of data
in pass 2, whatever the length of the session or the size of the map.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from hybridnav.datasets.progress import Progress
from hybridnav.datasets.records import CameraFrame
from hybridnav.stages.map.cloud import MapCloud, PlyStream
from hybridnav.stages.map.colorize import ColorStats, FrameColorizer
from hybridnav.stages.map.config import MapConfig
from hybridnav.stages.map.voxels import TileKey, VoxelHash
from scipy.spatial import cKDTree

HALO_M = 2.0
"""Neighbouring tiles' points within this of a tile join its neighbour search: 20
neighbours of a 10 cm voxel map lie within a few decimetres except for isolated points,
whose figure is then an underestimate that still marks them as outliers."""
SLAB_COLUMNS = 5
"""x, y, z, t (s), mean neighbour distance (m): float64 columns of a slab file."""
TILES = "tiles"
"""Folder of the tiled output (``map.tiled``), beside ``map.ply``."""


@dataclass
class OutlierStats:
    """Running sums of the mean neighbour distances (the cloud-wide part of the filter)."""

    n: int = 0
    total: float = 0.0
    squares: float = 0.0

    def add(self, d: np.ndarray) -> None:
        d = d[d > 0]
        self.n += len(d)
        self.total += float(d.sum())
        self.squares += float(np.square(d).sum())

    def threshold(self, std_ratio: float) -> float:
        """open3d's ``mean + std_ratio·std`` (std with n − 1) of the valid distances."""
        if self.n < 2:
            return math.inf
        mean = self.total / self.n
        var = max(0.0, (self.squares - self.n * mean * mean) / (self.n - 1))
        return mean + std_ratio * math.sqrt(var)


@dataclass
class MapSummary:
    """What the finished map holds, gathered while it was written."""

    points: int = 0
    before_filter: int = 0
    colored: int = 0
    lo: np.ndarray = field(default_factory=lambda: np.full(3, np.inf))
    hi: np.ndarray = field(default_factory=lambda: np.full(3, -np.inf))
    distances: list[np.ndarray] = field(default_factory=list)
    """Distances to the truth's surfaces, per written slab (float32)."""
    distances_aligned: list[np.ndarray] = field(default_factory=list)
    color: ColorStats | None = None
    tiles: int = 0
    peak_voxels: int = 0
    peak_slab_points: int = 0
    """Most points held in the colouring window at once (the boundedness figure of pass 2)."""


class Slabs:
    """Time slabs of points on disk (raw float64 rows), appended to by tile."""

    def __init__(self, folder: Path, slab_s: float) -> None:
        self.folder, self.slab_s = folder, slab_s
        folder.mkdir(parents=True, exist_ok=True)
        self.indices: set[int] = set()

    def path(self, k: int) -> Path:
        return self.folder / f"slab_{k}.f64"

    def append(self, rows: np.ndarray) -> None:
        slab = np.floor(rows[:, 3] / self.slab_s).astype(np.int64)
        order = np.argsort(slab, kind="stable")
        ks, starts = np.unique(slab[order], return_index=True)
        for k, a, b in zip(ks.tolist(), starts, [*starts[1:], len(order)], strict=True):
            with open(self.path(k), "ab") as fh:
                fh.write(np.ascontiguousarray(rows[order[a:b]]).tobytes())
            self.indices.add(k)

    def read(self, k: int) -> np.ndarray:
        path = self.path(k)
        rows = np.fromfile(path, np.float64).reshape(-1, SLAB_COLUMNS)
        path.unlink()
        return rows


def _means(voxels: VoxelHash, key: TileKey, cache: dict[TileKey, np.ndarray]) -> np.ndarray:
    """(n, 4) x, y, z, t of a tile's voxels, cached (pass 1 reads each tile ~9 times)."""
    if key not in cache:
        tile = voxels.tile(key)
        if tile is None:
            cache[key] = np.zeros((0, 4))
        else:
            p, t = tile.means()
            cache[key] = np.column_stack([p, t])
    return cache[key]


def _mean_knn_distance(context: np.ndarray, query: np.ndarray, k: int) -> np.ndarray:
    """Mean distance of every query point to its ``k`` nearest context points (itself
    included when it is one of them, as in open3d's filter).  scipy's ``cKDTree`` on both
    cores: on 2·10^5 points as fast as open3d's own filter (measured here, docs/throughput.md)."""
    d, _ = cKDTree(context).query(query, k=k, workers=-1)
    return d.reshape(len(query), -1).mean(axis=1)


def split_outliers(
    voxels: VoxelHash, slabs: Slabs, neighbors: int, progress: Callable[[int, str], Progress]
) -> OutlierStats:
    """Pass 1 (module docstring): every tile's points with their mean neighbour distance,
    into the time slabs; returns the cloud-wide sums."""
    stats = OutlierStats()
    keys = voxels.keys()
    cache: dict[TileKey, np.ndarray] = {}
    rank = {k: i for i, k in enumerate(keys)}
    size = voxels.tile_m
    bar = progress(len(keys), "map: outlier filter by tile")
    for i, key in enumerate(keys):
        own = _means(voxels, key, cache)
        x0, y0 = key[0] * size - HALO_M, key[1] * size - HALO_M
        x1, y1 = x0 + size + 2 * HALO_M, y0 + size + 2 * HALO_M
        halo = [own]
        for dx in (-1, 0, 1):
            for dy in (-1, 0, 1):
                other = (key[0] + dx, key[1] + dy)
                if (dx or dy) and other in rank:
                    p = _means(voxels, other, cache)
                    inside = (p[:, 0] >= x0) & (p[:, 0] < x1) & (p[:, 1] >= y0) & (p[:, 1] < y1)
                    halo.append(p[inside])
        context = np.concatenate(halo)[:, :3]
        mean_d = _mean_knn_distance(context, own[:, :3], min(neighbors, len(context)))
        stats.add(mean_d)
        slabs.append(np.column_stack([own, mean_d]))
        # Tiles reached more than two tiles ago are no neighbour of the later ones.
        for old in [
            c for c in cache if rank[c] < i - 8 and max(abs(c[0] - key[0]), abs(c[1] - key[1])) > 1
        ]:
            del cache[old]
        bar.advance()
    bar.close()
    return stats


class TileOutput:
    """One PLY per tile under ``tiles/`` and ``tiles/index.json`` (the tiled output)."""

    def __init__(self, folder: Path, tile_m: float) -> None:
        self.folder, self.tile_m = folder, tile_m
        self.streams: dict[TileKey, PlyStream] = {}

    def write(self, cloud: MapCloud) -> None:
        tiles = np.floor(cloud.points_W[:, :2] / self.tile_m).astype(np.int64)
        ids, inverse = np.unique(tiles, axis=0, return_inverse=True)
        inverse = inverse.ravel()
        for k, (tx, ty) in enumerate(ids.tolist()):
            sel = inverse == k
            key = (tx, ty)
            if key not in self.streams:
                self.streams[key] = PlyStream(self.folder / f"tile_{tx}_{ty}.ply")
            self.streams[key].write(
                MapCloud(cloud.points_W[sel], cloud.rgb[sel], cloud.colored[sel])
            )

    def close(self) -> int:
        index = []
        for (tx, ty), stream in sorted(self.streams.items()):
            stream.close()
            index.append(
                {
                    "file": stream.path.name,
                    "tile": [tx, ty],
                    "min_xy_m": [tx * self.tile_m, ty * self.tile_m],
                    "max_xy_m": [(tx + 1) * self.tile_m, (ty + 1) * self.tile_m],
                    "points": stream.vertices,
                }
            )
        self.folder.mkdir(parents=True, exist_ok=True)
        text = json.dumps({"tile_m": self.tile_m, "tiles": index}, indent=2) + "\n"
        (self.folder / "index.json").write_text(text, encoding="utf-8")
        return len(index)


@dataclass
class _Window:
    """Slabs in memory for the colouring: points sorted by time, colours, best time gaps."""

    slabs: dict[int, tuple[np.ndarray, np.ndarray, np.ndarray]] = field(default_factory=dict)
    """slab index -> (rows sorted, rgb, best_dt) of that slab."""
    pts: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.float32))
    t_ns: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    rgb: np.ndarray = field(default_factory=lambda: np.zeros((0, 3), np.uint8))
    best_dt: np.ndarray = field(default_factory=lambda: np.zeros(0))

    def rebuild(self, t0_ns: int) -> None:
        parts = [self.slabs[k] for k in sorted(self.slabs)]
        rows = np.concatenate([p[0] for p in parts]) if parts else np.zeros((0, SLAB_COLUMNS))
        self.pts = np.ascontiguousarray(rows[:, :3], np.float32)
        self.t_ns = t0_ns + np.round(rows[:, 3] * 1e9).astype(np.int64)
        self.rgb = np.concatenate([p[1] for p in parts]) if parts else np.zeros((0, 3), np.uint8)
        self.best_dt = np.concatenate([p[2] for p in parts]) if parts else np.zeros(0)

    def store(self) -> None:
        """Copy the window's colours back into the slabs (before the window changes)."""
        start = 0
        for k in sorted(self.slabs):
            rows, _, _ = self.slabs[k]
            end = start + len(rows)
            self.slabs[k] = (rows, self.rgb[start:end], self.best_dt[start:end])
            start = end

    def __len__(self) -> int:
        return len(self.t_ns)


class MapWriter:
    """Pass 2 (module docstring): slabs coloured, filtered, measured and written."""

    def __init__(
        self,
        config: MapConfig,
        t0_ns: int,
        slabs: Slabs,
        threshold: float,
        keep_all: bool,
        ply: PlyStream,
        tiles: TileOutput | None,
        distance: Callable[[np.ndarray], np.ndarray] | None,
        align: Callable[[np.ndarray], np.ndarray] | None,
    ) -> None:
        self.config, self.t0_ns, self.slabs, self.threshold = config, t0_ns, slabs, threshold
        self.keep_all = keep_all
        """A cloud of no more points than the filter's neighbours is kept whole (open3d's)."""
        self.ply, self.tile_out, self.distance, self.align = ply, tiles, distance, align
        self.summary = MapSummary()
        self.window = _Window()
        self.pending = sorted(slabs.indices)
        """Slabs on disk, in time order, not yet loaded."""

    def _load(self, k: int) -> None:
        rows = self.slabs.read(k)
        self.summary.before_filter += len(rows)
        d = rows[:, 4]
        if not self.keep_all:
            rows = rows[(d > 0) & (d < self.threshold)]
        order = np.lexsort((rows[:, 2], rows[:, 1], rows[:, 0], rows[:, 3]))
        rows = rows[order]
        self.window.slabs[k] = (
            rows,
            np.zeros((len(rows), 3), np.uint8),
            np.full(len(rows), np.inf),
        )

    def _emit(self, k: int) -> None:
        rows, rgb, best_dt = self.window.slabs.pop(k)
        colored = np.isfinite(best_dt)
        out = np.tile(np.asarray(self.config.uncolored_rgb, np.uint8), (len(rows), 1))
        out[colored] = rgb[colored]
        cloud = MapCloud(np.ascontiguousarray(rows[:, :3]), out, colored)
        self.ply.write(cloud)
        if self.tile_out is not None:
            self.tile_out.write(cloud)
        s = self.summary
        s.points += len(rows)
        s.colored += int(np.count_nonzero(colored))
        if len(rows):
            s.lo = np.minimum(s.lo, rows[:, :3].min(axis=0))
            s.hi = np.maximum(s.hi, rows[:, :3].max(axis=0))
            if self.distance is not None:
                s.distances.append(self.distance(cloud.points_W).astype(np.float32))
                if self.align is not None:
                    aligned = self.distance(self.align(cloud.points_W))
                    s.distances_aligned.append(aligned.astype(np.float32))

    def advance_to(self, t_ns: int, reach_ns: int) -> None:
        """Hold every slab overlapping ``[t_ns − reach, t_ns + reach]``; write out those
        before it (no later frame can colour or hide their points)."""
        slab_ns = self.slabs.slab_s * 1e9
        rel = t_ns - self.t0_ns
        first, last = math.floor((rel - reach_ns) / slab_ns), math.floor((rel + reach_ns) / slab_ns)
        done = [k for k in self.window.slabs if k < first]
        new = [k for k in self.pending if k <= last]
        if not done and not new:
            return
        self.window.store()
        for k in self.pending:
            if k > last:
                break
            self._load(k)
        self.pending = [k for k in self.pending if k > last]
        for k in sorted(k for k in self.window.slabs if k < first):
            self._emit(k)
        self.window.rebuild(self.t0_ns)
        self.summary.peak_slab_points = max(self.summary.peak_slab_points, len(self.window))

    def colour(self, frames: Iterable[CameraFrame], colorizer: FrameColorizer, stride: int) -> None:
        """Run every ``stride``-th frame over the slabs around it."""
        w = self.window
        for k, frame in enumerate(frames):
            if k % stride:
                continue
            self.advance_to(frame.t_ns, colorizer.occ_dt)
            if len(w):
                colorizer.apply(frame, w.pts, w.t_ns, w.rgb, w.best_dt)
        self.summary.color = colorizer.stats

    def close(self) -> MapSummary:
        """Write every remaining slab, then the PLY files."""
        self.window.store()
        for k in self.pending:
            self._load(k)
        self.pending = []
        for k in sorted(self.window.slabs):
            self._emit(k)
        self.ply.close()
        if self.tile_out is not None:
            self.summary.tiles = self.tile_out.close()
        return self.summary

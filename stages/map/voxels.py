"""A voxel hash of running sums, grouped in square tiles that go to disk when left alone.

The map of a long drive is bounded by the area it covers, not by its length, only if
what is accumulated is the voxel grid itself (not a list of per-chunk clouds), and it
fits in memory over an hour of new streets only if the parts the vehicle has left are
not kept.  Every voxel holds the sums of its beams' positions and times and their count
(so its mean is exact whatever the order beams arrive in); voxels are grouped in
``tile_m`` squares (x, y); a tile no beam has touched for ``idle_s`` seconds of data is
written to ``spill_dir`` and read back if the vehicle returns.  Memory is therefore the
tiles touched in the last ``idle_s`` seconds.
"""

from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hybridnav.datasets.errors import StageError

AXIS_BITS = 21
"""Bits per voxel index axis in the packed key: ±2^20 voxels (±104 km at 10 cm)."""
OFFSET = 1 << (AXIS_BITS - 1)
MASK = (1 << AXIS_BITS) - 1


@dataclass
class VoxelSums:
    """The voxels of one tile: sorted packed keys, sums of x, y, z, t and counts."""

    keys: np.ndarray
    """(n,) int64, sorted, unique."""
    sums: np.ndarray
    """(n, 4) float64: sums of x, y, z (m) and t (s)."""
    counts: np.ndarray
    """(n,) int64 beams per voxel."""

    @staticmethod
    def of(
        keys: np.ndarray, values: np.ndarray, counts: np.ndarray, runs: bool = False
    ) -> VoxelSums:
        """Sum rows of ``values`` and ``counts`` with equal ``keys``; ``runs``: the keys are
        a few sorted runs (a merge), which the stable sort (timsort) takes in linear time."""
        order = np.argsort(keys, kind="stable" if runs else "quicksort")
        k = keys[order]
        starts = np.flatnonzero(np.concatenate([[True], k[1:] != k[:-1]])) if len(k) else order
        return VoxelSums(
            k[starts],
            np.add.reduceat(values[order], starts, axis=0) if len(k) else values,
            np.add.reduceat(counts[order], starts) if len(k) else counts,
        )

    def merged(self, other: VoxelSums) -> VoxelSums:
        """The voxels of both (sums added where the keys are equal)."""
        return VoxelSums.of(
            np.concatenate([self.keys, other.keys]),
            np.concatenate([self.sums, other.sums]),
            np.concatenate([self.counts, other.counts]),
            runs=True,
        )

    def select(self, rows: np.ndarray) -> VoxelSums:
        return VoxelSums(self.keys[rows], self.sums[rows], self.counts[rows])

    def means(self) -> tuple[np.ndarray, np.ndarray]:
        """(n, 3) mean position and (n,) mean time (s) of every voxel."""
        mean = self.sums / self.counts[:, None]
        return mean[:, :3], mean[:, 3]

    def __len__(self) -> int:
        return len(self.keys)


def voxel_index(points: np.ndarray, voxel: float) -> np.ndarray:
    """(n, 3) int64 voxel indices ``floor(p / voxel)``.

    Raises:
        StageError: a point beyond the ±2^20-voxel range of the packed key (a trajectory
            spread over hundreds of kilometres).
    """
    index = np.floor(points / voxel).astype(np.int64)
    if len(index) and (index.min() < -OFFSET or index.max() >= OFFSET):
        raise StageError(
            f"map points beyond ±{OFFSET * voxel / 1000:.0f} km of the origin: "
            "the trajectory has left any plausible area"
        )
    return index


def pack(index: np.ndarray) -> np.ndarray:
    """One int64 key per voxel index row (21 bits per axis)."""
    u = (index + OFFSET).astype(np.int64)
    return (u[:, 0] << (2 * AXIS_BITS)) | (u[:, 1] << AXIS_BITS) | u[:, 2]


def unpack(keys: np.ndarray) -> np.ndarray:
    """Inverse of ``pack``: (n, 3) int64 voxel indices."""
    return np.column_stack(
        [((keys >> s) & MASK) - OFFSET for s in (2 * AXIS_BITS, AXIS_BITS, 0)]
    ).astype(np.int64)


TileKey = tuple[int, int]


class VoxelHash:
    """Voxel sums in tiles; idle tiles spilled to disk (see the module docstring)."""

    def __init__(self, voxel: float, tile_m: float, idle_s: float, spill_dir: Path | None) -> None:
        self.voxel = voxel
        self.tile_vox = max(1, round(tile_m / voxel))
        self.idle_s = idle_s
        self.spill_dir = spill_dir
        self._tiles: dict[TileKey, VoxelSums] = {}
        self._touched: dict[TileKey, float] = {}
        self._on_disk: set[TileKey] = set()
        self.first_seen: dict[TileKey, float] = {}
        """Data time (s) of a tile's earliest voxel (as first added): the order tiles are
        finished in."""
        self.peak_voxels = 0
        """Largest number of voxels held in memory at once (the boundedness figure)."""

    @property
    def tile_m(self) -> float:
        return self.tile_vox * self.voxel

    def add(self, points: np.ndarray, t_s: np.ndarray) -> None:
        """Add beams (world points and their times, s); then spill the idle tiles."""
        if len(points) == 0:
            return
        block = VoxelSums.of(
            pack(voxel_index(points, self.voxel)),
            np.column_stack([points, t_s]),
            np.ones(len(points), np.int64),
        )
        tiles = np.floor_divide(unpack(block.keys)[:, :2], self.tile_vox)
        tile_key = (tiles[:, 0] << 32) + tiles[:, 1]
        order = np.argsort(tile_key, kind="stable")
        sorted_key = tile_key[order]
        starts = np.flatnonzero(np.concatenate([[True], sorted_key[1:] != sorted_key[:-1]]))
        ends = [*starts[1:], len(order)]
        now = float(np.max(t_s))
        for a, b in zip(starts, ends, strict=True):
            rows = order[a:b]
            part = block.select(rows)
            key = (int(tiles[rows[0], 0]), int(tiles[rows[0], 1]))
            old = self._take(key)
            self._tiles[key] = part if old is None else old.merged(part)
            self._touched[key] = now
            first = float(np.min(part.sums[:, 3] / part.counts))
            self.first_seen[key] = min(self.first_seen.get(key, first), first)
        self.peak_voxels = max(self.peak_voxels, self.voxels_in_memory())
        self._spill_idle(now)

    def voxels_in_memory(self) -> int:
        return sum(len(v) for v in self._tiles.values())

    def _path(self, key: TileKey) -> Path:
        assert self.spill_dir is not None
        return self.spill_dir / f"voxels_{key[0]}_{key[1]}.npz"

    def _take(self, key: TileKey) -> VoxelSums | None:
        if key in self._tiles:
            return self._tiles.pop(key)
        if key in self._on_disk:
            self._on_disk.discard(key)
            path = self._path(key)
            with np.load(path) as z:
                tile = VoxelSums(z["keys"], z["sums"], z["counts"])
            path.unlink()
            return tile
        return None

    def _spill_idle(self, now: float) -> None:
        if self.spill_dir is None:
            return
        for key in [k for k, t in self._touched.items() if now - t > self.idle_s]:
            tile = self._tiles.pop(key)
            del self._touched[key]
            self.spill_dir.mkdir(parents=True, exist_ok=True)
            np.savez(self._path(key), keys=tile.keys, sums=tile.sums, counts=tile.counts)
            self._on_disk.add(key)

    def keys(self) -> list[TileKey]:
        """Every tile, in the order the vehicle first reached it."""
        return sorted(set(self._tiles) | self._on_disk, key=lambda k: self.first_seen[k])

    def tile(self, key: TileKey) -> VoxelSums | None:
        """One tile's voxels (read from disk when spilled, left where it is)."""
        if key in self._tiles:
            return self._tiles[key]
        if key in self._on_disk:
            with np.load(self._path(key)) as z:
                return VoxelSums(z["keys"], z["sums"], z["counts"])
        return None

    def tiles(self) -> Iterator[tuple[TileKey, VoxelSums]]:
        """Every tile in first-reached order, one at a time."""
        for key in self.keys():
            tile = self.tile(key)
            if tile is not None:
                yield key, tile

    def __len__(self) -> int:
        return sum(len(t) for _, t in self.tiles())

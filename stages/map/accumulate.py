"""Laser beams placed in the world along a trajectory, each at its own time.

Scans stream in; every beam is transformed with the body pose interpolated at
that beam's time (de-skewing), then blocks of scans are added to a tiled voxel
hash of running sums (``voxels.VoxelHash``), so that memory grows with the area
the vehicle covers in a short while, not with the size of the map or the length
of the session.  Each voxel keeps the mean time of its points, which the
colouring uses to find the camera frames that saw it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.geometry import transform_points
from hybridnav.datasets.pose_track import PoseTrack
from hybridnav.datasets.progress import Progress
from hybridnav.datasets.records import LaserScan
from hybridnav.stages.map.shadows import veiling_mask
from hybridnav.stages.map.voxels import VoxelHash


@dataclass
class LaserStats:
    """What happened to one laser's beams."""

    scans: int = 0
    returns: int = 0
    """Beams with a valid return (after the minimum range and the veiling filter)."""
    veiling: int = 0
    """Returns dropped as veiling points (mixed returns across a depth edge)."""
    outside_trajectory: int = 0
    """Returns whose time lies outside the trajectory (dropped, never extrapolated)."""


@dataclass
class Accumulated:
    """Voxel sums of every laser's world points and observation times (``voxels``)."""

    voxels: VoxelHash
    """Times in it are seconds after ``t0_ns``."""
    t0_ns: int
    stats: dict[str, LaserStats] = field(default_factory=dict)


@dataclass(frozen=True)
class BeamFilter:
    """Which returns of a scan go into the map."""

    min_range_m: float = 0.0
    """Returns closer than this are dropped (the platform itself)."""
    veil_min_angle_rad: float = 0.0
    """Veiling threshold of ``shadows.veiling_mask``; 0 keeps every return."""
    veil_neighbors: int = 1

    def veiling(self, scan: LaserScan) -> np.ndarray:
        """Mask of the beams the veiling test drops."""
        if self.veil_min_angle_rad <= 0.0:
            return np.zeros(scan.ranges.shape[0], dtype=bool)
        return veiling_mask(
            scan.ranges, scan.angle_increment, self.veil_min_angle_rad, self.veil_neighbors
        )


class _Block:
    """Beams collected until the next voxel pass."""

    def __init__(self) -> None:
        self.p_B: list[np.ndarray] = []
        self.t_ns: list[np.ndarray] = []
        self.scans = 0

    def add(self, p_B: np.ndarray, t_ns: np.ndarray) -> None:
        self.p_B.append(p_B)
        self.t_ns.append(t_ns)
        self.scans += 1

    def take(self) -> tuple[np.ndarray, np.ndarray]:
        p = np.concatenate(self.p_B) if self.p_B else np.zeros((0, 3))
        t = np.concatenate(self.t_ns) if self.t_ns else np.zeros(0, np.int64)
        self.p_B, self.t_ns, self.scans = [], [], 0
        return p, t


def _beams_B(scan: LaserScan, T_B_L: np.ndarray, keep: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The ``keep`` beams' end points in the body frame and their measurement times."""
    p_L = scan.points_L(with_invalid=True)[keep]
    return transform_points(T_B_L, p_L), scan.beam_times_ns[keep]


def accumulate(
    dataset: Dataset,
    mounts: dict[str, np.ndarray],
    track: PoseTrack,
    voxels: VoxelHash,
    chunk_scans: int,
    beams: BeamFilter,
    progress: Callable[[int, str], Progress],
) -> Accumulated:
    """Place every valid beam of the lasers ``mounts`` (name -> ``T_B_L``) in the world.

    Args:
        dataset: the navigation session.
        mounts: lasers to use and their placement on the body.
        track: ``T_W_B`` over time (interpolated at every beam time).
        voxels: the (empty) voxel hash the beams are added to.
        chunk_scans: scans placed per block added to the hash.
        beams: which returns are used.
        progress: progress factory (one step per scan).
    """
    t0_ns = track.span_ns[0]
    stats = {name: LaserStats() for name in mounts}
    block = _Block()

    def flush() -> None:
        p_B, t_ns = block.take()
        if len(t_ns) == 0:
            return
        voxels.add(track.place(t_ns, p_B), (t_ns - t0_ns) * 1e-9)

    total = sum(dataset.record_counts.get(name, 0) for name in mounts)
    bar = progress(total, "map: placing laser beams")
    for scan in dataset.stream(list(mounts)):
        if not isinstance(scan, LaserScan):
            continue
        st = stats[scan.sensor]
        st.scans += 1
        veil = beams.veiling(scan)
        keep = scan.valid & (scan.ranges >= beams.min_range_m) & ~veil
        st.veiling += int(np.count_nonzero(veil))
        p_B, t_ns = _beams_B(scan, mounts[scan.sensor], keep)
        inside = track.covers(t_ns)
        st.returns += len(t_ns)
        st.outside_trajectory += int(np.count_nonzero(~inside))
        if np.any(inside):
            block.add(p_B[inside], t_ns[inside])
        if block.scans >= chunk_scans:
            flush()
        bar.advance()
    flush()
    bar.close()
    return Accumulated(voxels, t0_ns, stats)

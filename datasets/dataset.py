"""What a reader gives a stage: a dataset's configuration, its streams and its truth.

One class serves native folders and bags alike; a reader fills in the
sensor configs and supplies per-sensor iterators.  Records come out in time
order, merged across sensors, one at a time, so that a long session never
has to be in memory.
"""

from __future__ import annotations

import heapq
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal

import numpy as np
from hybridnav.datasets.gnss import GnssFixes
from hybridnav.datasets.groundtruth import GroundTruth
from hybridnav.datasets.layout import DatasetInfo
from hybridnav.datasets.records import CameraFrame, ImuSample, LaserScan, Record
from hybridnav.datasets.sensors import CameraConfig, ImuConfig, LaserConfig


@dataclass(frozen=True)
class Skip:
    """A record left out on purpose (a corrupt image, a NaN IMU sample), counted, never hidden."""

    sensor: str
    path: Path
    record: str
    problem: str

    def __str__(self) -> str:
        return f"{self.path}: {self.record}: {self.problem}"


@dataclass(frozen=True)
class ImuArrays:
    """A whole IMU stream as arrays, for stages that integrate it (a few MB per hour)."""

    t_ns: np.ndarray
    gyro: np.ndarray
    accel: np.ndarray


StreamFactory = Callable[[], Iterator[Record]]

SourceFormat = Literal["native", "rosbag1", "rosbag2", "mcap", "kitti"]


@dataclass
class Dataset:
    """A readable dataset: configs, ground truth and per-sensor record streams.

    ``skips`` collects the records that streaming left out, so that ``inspect``
    and the run summary can count them; streaming a sensor twice does not
    count its skips twice.  ``warnings`` holds what the reader had to assume
    (a default IMU noise, a sensor without extrinsics), for the same reports.
    """

    root: Path
    info: DatasetInfo
    cameras: dict[str, CameraConfig] = field(default_factory=dict)
    lasers: dict[str, LaserConfig] = field(default_factory=dict)
    imus: dict[str, ImuConfig] = field(default_factory=dict)
    ground_truth: GroundTruth | None = None
    gnss: GnssFixes | None = None
    """Satellite fixes in W (native ``gnss0/``, a bag's ``NavSatFix``); ``None`` = none."""
    streams: dict[str, StreamFactory] = field(default_factory=dict, repr=False)
    skips: list[Skip] = field(default_factory=list)
    warnings: list[str] = field(default_factory=list)
    sources: dict[str, str] = field(default_factory=dict)
    """Where each sensor's records come from: its folder, or ``bag:topic``."""
    intrinsics_sources: dict[str, str] = field(default_factory=dict)
    """Where each camera's intrinsics come from (a bag's camchain file or CameraInfo topic;
    a native camera's ``sensor.yaml``), for ``inspect`` to say which was used."""
    record_counts: dict[str, int] = field(default_factory=dict)
    """Records each sensor's source holds (data rows, bag messages), skips included: the
    totals for progress bars and for ``inspect``, known without reading the records."""
    unordered: StreamFactory | None = field(default=None, repr=False)
    """One pass over every sensor's records in source order (a bag's message order), for
    readers of all records that do not need time order (``inspect``); cheaper than the
    merge when sensors share storage, as the compressed chunks of a ROS 1 bag do."""
    source_format: SourceFormat = "native"
    """What ``root`` is: a native folder, a ROS 1 bag, a ROS 2 bag folder, an MCAP file or
    a KITTI IMU + GPS folder."""
    _seen_skips: set[Skip] = field(default_factory=set, init=False, repr=False, compare=False)

    @property
    def name(self) -> str:
        return self.info.name

    def add_skip(self, skip: Skip) -> None:
        """Record a skipped record once, however often its stream is read."""
        if skip not in self._seen_skips:
            self._seen_skips.add(skip)
            self.skips.append(skip)

    def skips_of(self, sensor: str) -> list[Skip]:
        """The skips of one sensor, in the order they were found."""
        return [s for s in self.skips if s.sensor == sensor]

    @property
    def sensors(self) -> list[str]:
        """Every sensor name, cameras first, then lasers, then IMUs."""
        return [*self.cameras, *self.lasers, *self.imus]

    def stream(self, sensors: Iterable[str] | None = None) -> Iterator[Record]:
        """Records of ``sensors`` (all by default) merged in time order.

        Ties in time keep the order of ``sensors`` (by default ``self.sensors``: cameras,
        lasers, IMUs), so the merge is deterministic and the same for every reader.
        """
        names = [n for n in self.sensors if n in self.streams] if sensors is None else list(sensors)
        unknown = [n for n in names if n not in self.streams]
        if unknown:
            raise KeyError(f"no sensor {', '.join(unknown)} in {self.root}")
        iterators = [
            ((rec.t_ns, k, rec) for rec in self.streams[name]()) for k, name in enumerate(names)
        ]
        for _, _, rec in heapq.merge(*iterators, key=lambda item: (item[0], item[1])):
            yield rec

    def records_unordered(self) -> Iterator[Record]:
        """Every record of every sensor, each sensor's in time order, sensors interleaved in
        whatever order the source stores them."""
        if self.unordered is not None:
            yield from self.unordered()
            return
        for name in self.sensors:
            yield from self.streams[name]()

    def imu_samples(self, name: str = "imu0") -> Iterator[ImuSample]:
        """IMU samples of one sensor, in time order."""
        yield from self.streams[name]()  # type: ignore[misc]

    def scans(self, name: str = "scan0") -> Iterator[LaserScan]:
        """Laser scans of one sensor, in time order."""
        yield from self.streams[name]()  # type: ignore[misc]

    def frames(self, name: str = "cam0") -> Iterator[CameraFrame]:
        """Camera frames of one sensor, in time order (images load lazily)."""
        yield from self.streams[name]()  # type: ignore[misc]

    def imu_arrays(self, name: str = "imu0") -> ImuArrays:
        """The whole IMU stream as arrays (skipped samples left out)."""
        t, g, a = [], [], []
        for s in self.imu_samples(name):
            t.append(s.t_ns)
            g.append(s.gyro)
            a.append(s.accel)
        return ImuArrays(
            np.asarray(t, dtype=np.int64),
            np.asarray(g, dtype=float).reshape(-1, 3),
            np.asarray(a, dtype=float).reshape(-1, 3),
        )

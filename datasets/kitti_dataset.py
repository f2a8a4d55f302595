"""The KITTI IMU + GPS folder (``datasets.kitti``) opened as a navigation ``Dataset``.

So that ``hybridnav run KITTI_FOLDER --out OUT`` goes through the runner like any
other session (ingest, fuse, report; trajectories, metrics, recording), the three
KITTI files become one IMU stream ``imu0`` and ``Dataset.gnss``.  A folder is a KITTI
folder when it holds ``KittiEquivBiasedImu.txt`` and ``KittiGps_converted.txt``
(the gtsam wheel's ``gtsam/Data`` is one); ``datasets.open`` asks ``is_kitti_folder``.

The reader's findings (the first row's ``dt`` trap, the 1.92 s gap) go into
``Dataset.warnings``.  Gravity is GTSAM's example value, 9.8 m/s² (the accelerometer
bias absorbs the rest).  The fixes' noise is not in the files, so ``sigma_m`` stays
unknown and the run config's ``fuse.gnss.sigma_m`` applies (``stages.fuse.kitti_run``
holds the settings that reproduce GTSAM's example).
"""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.kitti import GPS_FILE, IMU_FILE, read_kitti
from hybridnav.datasets.layout import DatasetInfo
from hybridnav.datasets.records import ImuSample

KITTI_GRAVITY = 9.8
"""As in GTSAM's example (the accelerometer bias absorbs the difference to 9.80665)."""


def is_kitti_folder(path: Path) -> bool:
    """True when ``path`` holds the KITTI IMU and GPS files."""
    return (path / IMU_FILE).is_file() and (path / GPS_FILE).is_file()


def open_kitti(folder: Path | str) -> Dataset:
    """The KITTI folder as a navigation dataset with ``imu0`` and GNSS fixes.

    Raises:
        DatasetError: a missing file, a malformed line, non-increasing timestamps.
    """
    folder = Path(folder)
    session = read_kitti(folder)
    info = DatasetInfo(
        name=folder.name,
        kind="navigation",
        gravity=KITTI_GRAVITY,
        notes="KITTI IMU + GPS (gtsam example data), read by hybridnav.datasets.kitti",
    )
    ds = Dataset(root=folder, info=info, source_format="kitti")
    ds.imus["imu0"] = session.imu_config
    imu = session.imu

    def stream() -> Iterator[ImuSample]:
        for k in range(imu.t_ns.size):
            yield ImuSample(int(imu.t_ns[k]), imu.gyro[k].copy(), imu.accel[k].copy(), "imu0")

    ds.streams["imu0"] = stream
    ds.sources["imu0"] = str(folder / IMU_FILE)
    ds.record_counts["imu0"] = int(imu.t_ns.size)
    ds.gnss = session.gnss
    ds.warnings.extend(session.notes)
    return ds

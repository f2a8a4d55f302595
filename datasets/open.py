"""Open any supported dataset by looking at what the path is.

* a folder with ``dataset.yaml``: the native layout (SPEC section 4);
* a folder with ``metadata.yaml``: a ROS 2 bag (sqlite3 or MCAP storage);
* a ``.bag`` file: a ROS 1 bag;
* an ``.mcap`` file: an MCAP file read without ``metadata.yaml``;
* a folder with the KITTI IMU and GPS files (``datasets.kitti_dataset``).

The decision is made from names only, before anything is parsed, so that a
malformed file is reported by the reader that understands it.
"""

from __future__ import annotations

from pathlib import Path

from hybridnav.datasets import layout
from hybridnav.datasets.dataset import Dataset, SourceFormat
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.kitti_dataset import is_kitti_folder, open_kitti
from hybridnav.datasets.native import open_native
from hybridnav.datasets.topics import BagOptions

ROS2_METADATA = "metadata.yaml"


def dataset_format(path: Path) -> SourceFormat:
    """What kind of dataset ``path`` is, from its name and the files beside it.

    Raises:
        DatasetError: the path does not exist or is none of the supported kinds.
    """
    if path.is_dir():
        if (path / layout.DATASET_YAML).is_file():
            return "native"
        if (path / ROS2_METADATA).is_file():
            return "rosbag2"
        if is_kitti_folder(path):
            return "kitti"
        if any(path.glob("*.db3")) or any(path.glob("*.mcap")):
            raise DatasetError(
                path / ROS2_METADATA, "ROS 2 bag folder without metadata.yaml (open the .mcap)"
            )
        raise DatasetError(
            path / layout.DATASET_YAML,
            "missing dataset.yaml (not a native dataset folder, no metadata.yaml of a "
            "ROS 2 bag, no KITTI IMU + GPS files either)",
        )
    if path.is_file():
        suffix = path.suffix.lower()
        if suffix == ".bag":
            return "rosbag1"
        if suffix == ".mcap":
            return "mcap"
        if suffix == ".db3":
            raise DatasetError(path, "open the ROS 2 bag folder, not its .db3 file")
        raise DatasetError(path, "not a dataset folder, a .bag or an .mcap file")
    raise DatasetError(path, "dataset not found")


def open_dataset(path: Path | str, options: BagOptions | None = None) -> Dataset:
    """Open a native folder, a ROS 1 bag, a ROS 2 bag folder or an MCAP file.

    Args:
        path: the dataset.
        options: topic mapping, extrinsics and metadata for bags; ignored (with a
            warning in ``Dataset.warnings`` when any was set) for native folders,
            whose files say all of it.

    Raises:
        DatasetError: the dataset cannot be read; the message names file, record, problem.
        ConfigError: an options file (extrinsics, camchain, imu.yaml) is malformed.
    """
    path = Path(path)
    fmt = dataset_format(path)
    if fmt == "native":
        ds = open_native(path)
        if options is not None and options != BagOptions():
            ds.warnings.append("bag options (topics, extrinsics) ignored for a native dataset")
        return ds
    if fmt == "kitti":
        return open_kitti(path)
    from hybridnav.datasets.rosbag import open_bag

    return open_bag(path, options or BagOptions(), fmt)

"""Reader of the native dataset layout (SPEC section 4).

Opening a dataset reads only the small files (``dataset.yaml``, every
``sensor.yaml``, the ground truth) and the headers of ``ranges.npy``;
records are read as they are streamed: CSVs block by block, ``ranges.npy``
memory-mapped, images decoded on demand.  Inputs are never modified.

What is an error and what is a counted skip (docs/formats.md, "Error or skip"):
a malformed ``dataset.yaml``/``sensor.yaml``/``data.csv``/``ranges.npy`` is
an error, because nothing after it can be trusted; a NaN or infinite IMU
sample and a missing, empty or truncated image file are skips, because
users expect one bad record in thousands to be left out and counted.
"""

from __future__ import annotations

import tokenize
from collections.abc import Callable, Iterator
from pathlib import Path

import numpy as np
from hybridnav.datasets import layout
from hybridnav.datasets.confine import confine_read
from hybridnav.datasets.csvio import read_csv_blocks
from hybridnav.datasets.dataset import Dataset, Skip
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.gnss import read_gnss
from hybridnav.datasets.groundtruth import read_ground_truth
from hybridnav.datasets.images import image_file_problem, read_image_file
from hybridnav.datasets.limits import printable
from hybridnav.datasets.records import CameraFrame, ImuSample, LaserScan
from hybridnav.datasets.sensors import (
    CameraConfig,
    ImuConfig,
    LaserConfig,
    load_sensor_config,
    parse_model,
)
from hybridnav.datasets.yamlio import load_yaml

__all__ = ["open_native", "read_ground_truth", "resolve_inside"]

REMAP_ROWS = 4096
"""Scans read per memory mapping of ``ranges.npy`` (about 18 MB of pages for 1081 beams)."""


def open_native(root: Path | str) -> Dataset:
    """Open a native dataset folder; raise ``DatasetError`` for anything malformed."""
    root = Path(root)
    if not root.is_dir():
        raise DatasetError(root, "dataset folder not found")
    _confine_entries(root)
    info_path = root / layout.DATASET_YAML
    if not info_path.is_file():
        raise DatasetError(info_path, "missing dataset.yaml (is this a dataset folder?)")
    info = parse_model(layout.DatasetInfo, load_yaml(info_path), info_path)
    if info.kind == "calibration" and info.stand is None:
        raise DatasetError(info_path, "a calibration session needs a stand", "key 'stand'")
    ds = Dataset(root=root, info=info)
    for folder in sorted(p for p in root.iterdir() if p.is_dir()):
        kind = layout.sensor_kind(folder.name)
        if kind is None:
            continue
        cfg_path = folder / layout.SENSOR_YAML
        if kind == "camera":
            ds.cameras[folder.name] = load_sensor_config(cfg_path, CameraConfig)
            ds.intrinsics_sources[folder.name] = str(cfg_path)
            ds.streams[folder.name] = _camera_stream(ds, folder)
        elif kind == "laser":
            cfg = load_sensor_config(cfg_path, LaserConfig)
            ds.lasers[folder.name] = cfg
            _check_ranges_files(folder, cfg)
            ds.streams[folder.name] = _laser_stream(folder, cfg)
        else:
            ds.imus[folder.name] = load_sensor_config(cfg_path, ImuConfig)
            ds.streams[folder.name] = _imu_stream(ds, folder)
    for name in ds.streams:
        ds.sources[name] = str(root / name)
        ds.record_counts[name] = _count_rows(root / name / layout.DATA_CSV)
    ds.ground_truth = read_ground_truth(root)
    ds.gnss = read_gnss(root)
    return ds


def _confine_entries(root: Path) -> None:
    """Refuse a dataset whose small files or folders are links leading out of it.

    Every entry of the root and of each folder directly below it (a sensor
    folder, its ``data.csv``, ``sensor.yaml``, ``ranges.npy``, ``data/``, the
    ground truth) that is a symbolic link must resolve inside the dataset;
    image files, the many entries of ``cam<N>/data/``, are confined one by one
    as they are streamed (``resolve_inside``).
    """
    confine_read(root, [root], "dataset folder")
    for entry in _entries(root):
        if entry.is_symlink():
            confine_read(entry, [root])
        if entry.is_dir() and not entry.is_symlink():
            for inner in _entries(entry):
                if inner.is_symlink():
                    confine_read(inner, [root])


def _entries(folder: Path) -> list[Path]:
    try:
        return sorted(folder.iterdir())
    except OSError as exc:
        raise DatasetError(folder, f"folder cannot be listed ({exc.strerror})") from exc


def _count_rows(path: Path) -> int:
    """Data rows of a CSV (lines after the header), counted in 1 MiB chunks without parsing."""
    if not path.is_file():
        return 0
    newlines, last = 0, b"\n"
    with open(path, "rb") as fh:
        while chunk := fh.read(1 << 20):
            newlines += chunk.count(b"\n")
            last = chunk[-1:]
    lines = newlines + (0 if last == b"\n" else 1)
    return max(0, lines - 1)


def _imu_stream(ds: Dataset, folder: Path) -> Callable[[], Iterator[ImuSample]]:
    path = folder / layout.DATA_CSV
    name = folder.name

    def stream() -> Iterator[ImuSample]:
        for block in read_csv_blocks(path, len(layout.IMU_HEADER)):
            values = np.asarray(block.values)
            finite = np.all(np.isfinite(values), axis=1)
            for i in np.flatnonzero(~finite):
                line = f"line {block.first_line + int(i)}"
                ds.add_skip(Skip(name, path, line, "NaN or inf in IMU sample"))
            for t, row in zip(block.t_ns[finite], values[finite], strict=True):
                yield ImuSample(int(t), row[:3].copy(), row[3:].copy(), name)

    return stream


def _load_npy(path: Path) -> np.ndarray:
    try:
        return np.load(path, mmap_mode="r", allow_pickle=False)
    except (ValueError, OSError, EOFError, SyntaxError, tokenize.TokenError) as exc:
        # numpy parses the header with ``ast``/``tokenize``: a mangled one raises those.
        raise DatasetError(path, f"not a readable .npy file ({exc})") from exc


def _check_ranges_files(folder: Path, cfg: LaserConfig) -> None:
    """Validate the shape and dtype of ``ranges.npy`` (and ``intensities.npy``) when opening.

    Only the ``.npy`` headers are read; a float64 file is accepted (it is read
    as float32) because converters often write one.
    """
    ranges_path = folder / layout.RANGES_NPY
    if not ranges_path.is_file():
        raise DatasetError(ranges_path, "file not found")
    rows = None
    for file_name in (layout.RANGES_NPY, layout.INTENSITIES_NPY):
        path = folder / file_name
        if not path.is_file():
            continue
        arr = _load_npy(path)
        if arr.ndim != 2 or arr.shape[1] != cfg.num_beams:
            raise DatasetError(
                path,
                f"shape {arr.shape}, expected (rows, {cfg.num_beams}): "
                f"num_beams in {layout.SENSOR_YAML} is {cfg.num_beams}",
            )
        if arr.dtype.kind != "f" or arr.dtype.itemsize not in (4, 8):
            raise DatasetError(path, f"dtype {arr.dtype}, expected float32")
        if rows is not None and arr.shape[0] != rows:
            raise DatasetError(path, f"{arr.shape[0]} rows but {layout.RANGES_NPY} has {rows}")
        rows = arr.shape[0]


def _laser_stream(folder: Path, cfg: LaserConfig) -> Callable[[], Iterator[LaserScan]]:
    csv_path = folder / layout.DATA_CSV
    ranges_path = folder / layout.RANGES_NPY
    intensities_path = folder / layout.INTENSITIES_NPY
    name = folder.name

    def stream() -> Iterator[LaserScan]:
        ranges = _load_npy(ranges_path)
        intensities = _load_npy(intensities_path) if intensities_path.is_file() else None
        n_rows = ranges.shape[0]
        for block in read_csv_blocks(csv_path, len(layout.LASER_HEADER), block_lines=REMAP_ROWS):
            # A fresh mapping per block releases the pages read so far, so the resident
            # size stays at one block however long the session is.
            ranges = _load_npy(ranges_path)
            if intensities is not None:
                intensities = _load_npy(intensities_path)
            rows = np.asarray(block.values)[:, 0]
            for k, (t, row_f) in enumerate(zip(block.t_ns, rows, strict=True)):
                if not (np.isfinite(row_f) and row_f == int(row_f) and 0 <= row_f < n_rows):
                    raise DatasetError(
                        csv_path,
                        f"row {row_f:g} is not a row of {layout.RANGES_NPY} ({n_rows} rows)",
                        f"line {block.first_line + k}",
                    )
                row = int(row_f)
                r = np.array(ranges[row], dtype=np.float32)
                with np.errstate(invalid="ignore"):
                    r[~((r >= cfg.range_min) & (r <= cfg.range_max))] = np.nan
                yield LaserScan(
                    t_ns=int(t),
                    ranges=r,
                    angle_min=cfg.angle_min,
                    angle_increment=cfg.angle_increment,
                    time_increment=cfg.time_increment,
                    intensities=None if intensities is None else np.array(intensities[row]),
                    sensor=name,
                    index=row,
                )

    return stream


def resolve_inside(root: Path, csv_path: Path, name: str, line: int) -> Path:
    """The file ``name`` of a ``data.csv`` row, refused unless it lies inside the dataset.

    Absolute paths, ``..`` components and symbolic links leading out of the
    dataset are all refused: a dataset is untrusted input and must not make
    hybridnav read files elsewhere.
    """
    if not name.isprintable():
        shown = printable(name, 80)
        raise DatasetError(csv_path, f"filename '{shown}' holds control characters", f"line {line}")
    candidate = Path(name)
    if name == "" or candidate.is_absolute() or ".." in candidate.parts:
        raise DatasetError(
            csv_path, f"filename {name!r} points outside the dataset", f"line {line}"
        )
    path = csv_path.parent / layout.IMAGE_DIR / candidate
    try:
        return confine_read(path, [root], "image file")
    except DatasetError as exc:
        raise DatasetError(csv_path, f"filename {name!r}: {exc.problem}", f"line {line}") from exc


def _image_loader(path: Path, record: str) -> Callable[[], np.ndarray]:
    def load() -> np.ndarray:
        return read_image_file(path, record)

    return load


def _camera_stream(ds: Dataset, folder: Path) -> Callable[[], Iterator[CameraFrame]]:
    csv_path = folder / layout.DATA_CSV
    name = folder.name

    def stream() -> Iterator[CameraFrame]:
        for block in read_csv_blocks(csv_path, len(layout.CAMERA_HEADER), text_column=True):
            for k, (t, file_name) in enumerate(zip(block.t_ns, block.values, strict=True)):
                line = block.first_line + k
                path = resolve_inside(ds.root, csv_path, str(file_name), line)
                record = f"{csv_path.parent.name}/{csv_path.name} line {line}"
                problem = image_file_problem(path)
                if problem is not None:
                    ds.add_skip(Skip(name, path, record, problem))
                    continue
                yield CameraFrame(
                    t_ns=int(t),
                    source=str(path),
                    loader=_image_loader(path, record),
                    sensor=name,
                    index=line - 2,
                )

    return stream

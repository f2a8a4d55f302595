"""Reader of the KITTI IMU + GPS excerpt that ships with the gtsam wheel.

``gtsam/Data`` holds real KITTI OXTS data converted by GTSAM's authors:

* ``KittiEquivBiasedImu.txt``: ``Time dt accelX accelY accelZ omegaX omegaY omegaZ``,
  space separated, seconds, 100 Hz, body frame x forward, y left, z up;
* ``KittiGps_converted.txt``: ``Time,X,Y,Z``, 1 Hz, already in a local metric
  frame (x east, y north, z up);
* ``KittiEquivBiasedImu_metadata.txt``: body→IMU pose and noise sigmas.

Two traps in the IMU file (see ``/work/shared/data/real/README.md``): the first
row's ``dt`` equals its timestamp (time since an epoch, not since a previous
sample), and the second row follows the first after a 1.92 s gap.  This
reader never uses the ``dt`` column for integration: intervals come from the
timestamps, as for every other hybridnav dataset, so the first trap cannot
inject a 46 534 s step.  The gap is kept (the data really has it) and
reported in ``KittiSession.notes``; the fuse stage starts after it.

Noise interpretation (GTSAM's example uses the same numbers): the accelerometer
and gyroscope sigmas are continuous-time densities (per √Hz); the bias sigmas
are per-sample random-walk steps, so their densities are ``sigma / sqrt(dt)``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from hybridnav.datasets.dataset import ImuArrays
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.geometry import is_rigid, make_T, so3_exp
from hybridnav.datasets.gnss import GnssFixes
from hybridnav.datasets.sensors import ImuConfig

IMU_FILE = "KittiEquivBiasedImu.txt"
GPS_FILE = "KittiGps_converted.txt"
METADATA_FILE = "KittiEquivBiasedImu_metadata.txt"
IMU_HEADER = ("Time", "dt", "accelX", "accelY", "accelZ", "omegaX", "omegaY", "omegaZ")
GPS_HEADER = ("Time", "X", "Y", "Z")
METADATA_HEADER = (
    "BodyPtx", "BodyPty", "BodyPtz", "BodyPrx", "BodyPry", "BodyPrz", "AccelerometerSigma",
    "GyroscopeSigma", "IntegrationSigma", "AccelerometerBiasSigma", "GyroscopeBiasSigma",
    "AverageDeltaT",
)  # fmt: skip
GAP_FACTOR = 3.0
"""An interval longer than this many nominal sample periods is reported as a gap."""
DT_TOLERANCE_S = 1e-6


@dataclass(frozen=True)
class KittiSession:
    """The KITTI excerpt as hybridnav types, with what the reader found wrong in it."""

    imu: ImuArrays
    imu_config: ImuConfig
    gnss: GnssFixes
    notes: list[str] = field(default_factory=list)


def example_file(name: str) -> Path:
    """Path of a file of gtsam's example data (``gtsam.findExampleDataFile``)."""
    import gtsam

    try:
        return Path(gtsam.findExampleDataFile(name))
    except (RuntimeError, IndexError) as exc:
        raise DatasetError(name, "not found in the gtsam wheel's example data") from exc


def _read_table(path: Path, header: tuple[str, ...], sep: str | None) -> np.ndarray:
    """Rows of a headed numeric table; any malformed line is an error naming it."""
    if not path.is_file():
        raise DatasetError(path, "file not found")
    lines = path.read_text(encoding="utf-8").splitlines()
    if not lines or tuple(lines[0].replace(",", " ").split()) != header:
        raise DatasetError(path, f"header is not {' '.join(header)}", "line 1")
    rows = []
    for number, line in enumerate(lines[1:], start=2):
        if not line.strip():
            continue
        fields = line.split(sep)
        if len(fields) != len(header):
            problem = f"{len(fields)} fields, expected {len(header)}"
            raise DatasetError(path, problem, f"line {number}")
        try:
            values = [float(f) for f in fields]
        except ValueError as exc:
            raise DatasetError(path, "a field is not a number", f"line {number}") from exc
        if not all(math.isfinite(v) for v in values):
            raise DatasetError(path, "NaN or infinite value", f"line {number}")
        rows.append(values)
    if not rows:
        raise DatasetError(path, "no data rows")
    return np.asarray(rows, dtype=float)


def _seconds_to_ns(t_s: np.ndarray, path: Path) -> np.ndarray:
    t_ns = np.round(t_s * 1e9).astype(np.int64)
    bad = np.flatnonzero(np.diff(t_ns) <= 0)
    if bad.size:
        raise DatasetError(path, "timestamps not strictly increasing", f"line {int(bad[0]) + 3}")
    return t_ns


def read_metadata(path: Path) -> tuple[ImuConfig, float]:
    """The IMU's noise model and mounting from the metadata file, and its average dt."""
    row = _read_table(path, METADATA_HEADER, None)[0]
    tx, ty, tz, rx, ry, rz, acc, gyro, _integration, acc_bias, gyro_bias, dt = row
    T_B_S = make_T(so3_exp(np.array([0.0, 0.0, rz])) @ so3_exp(np.array([0.0, ry, 0.0]))
                   @ so3_exp(np.array([rx, 0.0, 0.0])), np.array([tx, ty, tz]))  # fmt: skip
    if not is_rigid(T_B_S):
        raise DatasetError(path, "body→IMU pose is not rigid", "line 2")
    config = ImuConfig(
        gyroscope_noise_density=gyro,
        gyroscope_random_walk=gyro_bias / math.sqrt(dt),
        accelerometer_noise_density=acc,
        accelerometer_random_walk=acc_bias / math.sqrt(dt),
        rate_hz=1.0 / dt,
        T_BS=T_B_S,
    )
    return config, float(dt)


def read_imu(path: Path, nominal_dt: float) -> tuple[ImuArrays, list[str]]:
    """IMU samples of the KITTI file (all kept) and notes on its ``dt`` column and gaps."""
    table = _read_table(path, IMU_HEADER, " ")
    t_ns = _seconds_to_ns(table[:, 0], path)
    notes = []
    if abs(table[0, 1] - table[0, 0]) < DT_TOLERANCE_S:
        notes.append(
            f"{path.name} line 2: dt equals the timestamp ({table[0, 1]:.3f} s); "
            "dt column ignored, intervals taken from timestamps"
        )
    intervals = np.diff(t_ns) * 1e-9
    mismatch = np.flatnonzero(np.abs(table[1:, 1] - intervals) > DT_TOLERANCE_S)
    if mismatch.size:
        notes.append(
            f"{path.name}: dt column disagrees with the timestamps on {mismatch.size} rows "
            f"(first line {int(mismatch[0]) + 3}); timestamps used"
        )
    for k in np.flatnonzero(intervals > GAP_FACTOR * nominal_dt):
        notes.append(
            f"{path.name} lines {k + 2}-{k + 3}: IMU gap of {intervals[k]:.3f} s "
            f"(nominal {nominal_dt:.4f} s)"
        )
    imu = ImuArrays(t_ns=t_ns, gyro=table[:, 5:8].copy(), accel=table[:, 2:5].copy())
    return imu, notes


def read_gps(path: Path) -> GnssFixes:
    """GPS fixes, already in the local metric frame; their noise is not stated in the file."""
    table = _read_table(path, GPS_HEADER, ",")
    return GnssFixes(t_ns=_seconds_to_ns(table[:, 0], path), p_W=table[:, 1:4].copy())


def read_kitti(folder: Path | None = None) -> KittiSession:
    """Read the three KITTI files from ``folder`` (default: the gtsam wheel's data folder).

    Raises:
        DatasetError: a missing file, a malformed line, non-increasing timestamps.
    """
    if folder is None:
        folder = example_file(IMU_FILE).parent
    imu_config, dt = read_metadata(folder / METADATA_FILE)
    imu, notes = read_imu(folder / IMU_FILE, dt)
    gnss = read_gps(folder / GPS_FILE)
    return KittiSession(imu=imu, imu_config=imu_config, gnss=gnss, notes=notes)

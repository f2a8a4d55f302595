"""What a dataset holds and what is wrong with it: ``hybridnav inspect`` and ``inspect.json``.

Every sensor is streamed once, record by record, so inspecting a one-hour
session needs no more memory than one record plus eight bytes of timestamp
per record.  Input that cannot be read at all raises ``DatasetError`` (the
CLI prints it as one line); what can be read but looks wrong (a skipped
record, a gap, a rate far from ``rate_hz``, an image of the wrong size) is a
``Problem`` in the report, each naming the file and the record.
"""

from __future__ import annotations

from array import array
from collections.abc import Callable
from typing import Literal

import numpy as np
from hybridnav.datasets.dataset import Dataset, Skip
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.groundtruth import ground_truth_parts
from hybridnav.datasets.progress import Progress, no_progress
from hybridnav.datasets.records import CameraFrame, ImuSample, LaserScan
from pydantic import BaseModel, ConfigDict

GAP_FACTOR = 5.0
"""A step longer than this many median periods is reported as a gap."""
RATE_TOLERANCE = 0.2
"""Relative difference between measured and configured rate that is reported."""


class _Frozen(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class Problem(_Frozen):
    """One thing found wrong, naming where it is."""

    severity: Literal["skip", "warning"]
    """``skip``: a record left out and counted; ``warning``: readable but suspicious."""
    sensor: str | None
    path: str
    record: str | None
    problem: str

    def __str__(self) -> str:
        where = self.path if self.record is None else f"{self.path}: {self.record}"
        return f"{where}: {self.problem}"


class SensorReport(_Frozen):
    """Per-sensor figures; fields of other sensor kinds are ``None``."""

    name: str
    kind: Literal["camera", "laser", "imu"]
    source: str
    """Folder of a native sensor, or ``bag:topic``."""
    records: int
    """Records read (skips excluded)."""
    skipped: int
    t_first_ns: int | None
    t_last_ns: int | None
    duration_s: float | None
    rate_hz: float | None
    """Measured: (records − 1) / duration."""
    nominal_rate_hz: float
    """``rate_hz`` of the sensor's config."""
    median_period_s: float | None
    largest_gap_s: float | None
    largest_gap_after_ns: int | None
    """Timestamp of the record before the largest gap."""
    gaps: int
    """Steps longer than ``GAP_FACTOR`` median periods."""
    beams: int | None = None
    beams_total: int | None = None
    no_return_beams: int | None = None
    """Beams without a valid return (NaN, placeholder codes, outside [range_min, range_max])."""
    return_fraction: float | None = None
    range_min_m: float | None = None
    range_max_m: float | None = None
    range_mean_m: float | None = None
    image_size: tuple[int, int] | None = None
    """Width, height of the first decoded image."""
    image_type: str | None = None
    """``uint8 grey``, ``uint8 BGR``, ``uint16 grey``."""
    intrinsics: str | None = None
    """Where a camera's intrinsics come from (``Dataset.intrinsics_sources``)."""
    images_decoded: int | None = None
    gyro_norm_mean_rad_s: float | None = None
    accel_norm_mean_m_s2: float | None = None


class InspectReport(_Frozen):
    """Everything ``hybridnav inspect`` shows; plain JSON (no NaN: ``null``)."""

    dataset: str
    kind: str
    source_format: str
    root: str
    stand: str | None
    t_first_ns: int | None
    t_last_ns: int | None
    duration_s: float | None
    sensors: list[SensorReport]
    ground_truth: list[str]
    """Parts of the ground truth present (``states``, ``T_C_L``, ...)."""
    skipped: int
    problems: list[Problem]

    def to_json(self) -> str:
        """The report as indented JSON, stable key order."""
        return self.model_dump_json(indent=2) + "\n"


class _Times:
    """Timestamps of one stream kept as 8 bytes each, for rate and gap figures."""

    def __init__(self) -> None:
        self.t = array("q")

    def figures(self) -> dict[str, float | int | None]:
        t = np.frombuffer(self.t, dtype=np.int64) if len(self.t) else np.zeros(0, np.int64)
        out: dict[str, float | int | None] = dict.fromkeys(
            ("t_first_ns", "t_last_ns", "duration_s", "rate_hz", "median_period_s",
             "largest_gap_s", "largest_gap_after_ns"),
        )  # fmt: skip
        out["gaps"] = 0
        if t.size == 0:
            return out
        out["t_first_ns"], out["t_last_ns"] = int(t[0]), int(t[-1])
        out["duration_s"] = (int(t[-1]) - int(t[0])) * 1e-9
        if t.size < 2:
            return out
        dt = np.diff(t)
        k = int(np.argmax(dt))
        median = float(np.median(dt))
        out["rate_hz"] = (t.size - 1) / out["duration_s"]
        out["median_period_s"] = median * 1e-9
        out["largest_gap_s"] = float(dt[k]) * 1e-9
        out["largest_gap_after_ns"] = int(t[k])
        out["gaps"] = int(np.count_nonzero(dt > GAP_FACTOR * median))
        return out


def _image_type(image: np.ndarray) -> str:
    return f"{image.dtype} {'BGR' if image.ndim == 3 else 'grey'}"


def inspect_dataset(
    ds: Dataset,
    decode_images: bool = True,
    progress: Callable[[int, str], Progress] = no_progress,
    decode_first: bool = False,
) -> InspectReport:
    """Read every record of ``ds`` once and report what it holds and what is wrong.

    Records are read in the source's own order (``Dataset.records_unordered``: one pass
    over a bag instead of one per topic), since no figure here depends on the order
    across sensors.

    Args:
        ds: an opened dataset.
        decode_images: decode every image (finds corrupt files, checks sizes); with
            ``False`` only the cheap file checks of the reader run.
        progress: progress factory (``StageContext.progress``).
        decode_first: without ``decode_images``, still decode each camera's first image
            (its size and type are in the report; the rest is left to the stages that
            decode, which skip and count an image that fails).

    Raises:
        DatasetError: a stream that cannot be read (the problem names file and record).
    """
    problems: list[Problem] = []
    times = {name: _Times() for name in ds.sensors}
    stats = {name: _Stats(_kind(ds, name)) for name in ds.sensors}
    total = sum(ds.record_counts.get(name, 0) for name in ds.sensors)
    bar = progress(total, f"inspect {ds.name}")
    try:
        for rec in ds.records_unordered():
            times[rec.sensor].t.append(rec.t_ns)
            stats[rec.sensor].add(ds, rec, decode_images, problems, decode_first)
            bar.advance()
    finally:
        bar.close()
    sensors = [_sensor_report(ds, n, times[n], stats[n], problems) for n in ds.sensors]
    problems[:0] = [
        Problem(
            severity="skip", sensor=s.sensor, path=str(s.path), record=s.record, problem=s.problem
        )
        for s in ds.skips
    ]
    problems.extend(_session_problems(ds, sensors))
    firsts = [s.t_first_ns for s in sensors if s.t_first_ns is not None]
    lasts = [s.t_last_ns for s in sensors if s.t_last_ns is not None]
    t0, t1 = (min(firsts), max(lasts)) if firsts else (None, None)
    return InspectReport(
        dataset=ds.name,
        kind=ds.info.kind,
        source_format=ds.source_format,
        root=str(ds.root),
        stand=None if ds.info.stand is None else ds.info.stand.type,
        t_first_ns=t0,
        t_last_ns=t1,
        duration_s=None if t0 is None or t1 is None else (t1 - t0) * 1e-9,
        sensors=sensors,
        ground_truth=ground_truth_parts(ds.ground_truth),
        skipped=len(ds.skips),
        problems=problems,
    )


def _kind(ds: Dataset, name: str) -> Literal["camera", "laser", "imu"]:
    if name in ds.cameras:
        return "camera"
    return "laser" if name in ds.lasers else "imu"


def _sensor_report(
    ds: Dataset, name: str, times: _Times, stats: _Stats, problems: list[Problem]
) -> SensorReport:
    kind = _kind(ds, name)
    configs = {"camera": ds.cameras, "laser": ds.lasers, "imu": ds.imus}[kind]
    source = ds.sources.get(name, str(ds.root / name))
    report = SensorReport(
        name=name,
        kind=kind,
        source=source,
        records=len(times.t),
        skipped=len(ds.skips_of(name)),
        nominal_rate_hz=configs[name].rate_hz,
        **times.figures(),  # type: ignore[arg-type]
        **stats.fields(),
        intrinsics=ds.intrinsics_sources.get(name),
    )
    problems.extend(_sensor_problems(ds, report, source))
    return report


class _Stats:
    """Running per-kind statistics of one stream."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self.n = 0
        self.beams: int | None = None
        self.total = self.valid = 0
        self.r_sum = 0.0
        self.r_min, self.r_max = np.inf, -np.inf
        self.gyro_sum = self.accel_sum = 0.0
        self.image_size: tuple[int, int] | None = None
        self.image_type: str | None = None
        self.decoded = 0
        self.bad_size = 0

    def add(
        self, ds: Dataset, rec: object, decode: bool, problems: list[Problem], first: bool
    ) -> None:
        self.n += 1
        if isinstance(rec, LaserScan):
            r = rec.ranges[np.isfinite(rec.ranges)]
            self.beams = rec.ranges.shape[0] if self.beams is None else self.beams
            self.total += rec.ranges.shape[0]
            self.valid += r.size
            if r.size:
                self.r_sum += float(r.sum(dtype=np.float64))
                self.r_min = min(self.r_min, float(r.min()))
                self.r_max = max(self.r_max, float(r.max()))
        elif isinstance(rec, ImuSample):
            self.gyro_sum += float(np.linalg.norm(rec.gyro))
            self.accel_sum += float(np.linalg.norm(rec.accel))
        elif isinstance(rec, CameraFrame) and (decode or (first and self.image_size is None)):
            self._add_image(ds, rec, problems)

    def _add_image(self, ds: Dataset, rec: CameraFrame, problems: list[Problem]) -> None:
        try:
            image = rec.image()
        except DatasetError as exc:
            ds.add_skip(Skip(rec.sensor, exc.path, exc.record or rec.source, exc.problem))
            return
        self.decoded += 1
        size = (int(image.shape[1]), int(image.shape[0]))
        if self.image_size is None:
            self.image_size, self.image_type = size, _image_type(image)
        expected = ds.cameras[rec.sensor].resolution
        if size != tuple(expected):
            self.bad_size += 1
            if self.bad_size == 1:
                problems.append(
                    Problem(
                        severity="warning",
                        sensor=rec.sensor,
                        path=rec.source,
                        record=f"t={rec.t_ns} ns",
                        problem=f"image is {size[0]}x{size[1]}, sensor config says "
                        f"{expected[0]}x{expected[1]} (first of the mismatching images)",
                    )
                )

    def fields(self) -> dict[str, object]:
        if self.kind == "laser":
            return {
                "beams": self.beams,
                "beams_total": self.total,
                "no_return_beams": self.total - self.valid,
                "return_fraction": self.valid / self.total if self.total else None,
                "range_min_m": self.r_min if self.valid else None,
                "range_max_m": self.r_max if self.valid else None,
                "range_mean_m": self.r_sum / self.valid if self.valid else None,
            }
        if self.kind == "imu":
            return {
                "gyro_norm_mean_rad_s": self.gyro_sum / self.n if self.n else None,
                "accel_norm_mean_m_s2": self.accel_sum / self.n if self.n else None,
            }
        return {
            "image_size": self.image_size,
            "image_type": self.image_type,
            "images_decoded": self.decoded,
        }


def _warning(sensor: str | None, path: str, record: str | None, problem: str) -> Problem:
    return Problem(severity="warning", sensor=sensor, path=path, record=record, problem=problem)


def _sensor_problems(ds: Dataset, s: SensorReport, source: str) -> list[Problem]:
    out = []
    if s.records == 0:
        out.append(_warning(s.name, source, None, "no records"))
        return out
    # A stand session records a few scans or frames per view, not a continuous stream: its
    # measured rate says how often views were taken, nothing about the device's rate_hz.
    continuous = ds.info.kind == "navigation"
    if (
        continuous
        and s.rate_hz is not None
        and abs(s.rate_hz / s.nominal_rate_hz - 1.0) > RATE_TOLERANCE
    ):
        out.append(
            _warning(
                s.name,
                source,
                None,
                f"measured rate {s.rate_hz:.3g} Hz differs from rate_hz {s.nominal_rate_hz:.3g}",
            )
        )
    if s.gaps:
        out.append(
            _warning(
                s.name,
                source,
                f"after t={s.largest_gap_after_ns} ns",
                f"{s.gaps} gap(s) longer than {GAP_FACTOR:g} median periods; the largest is "
                f"{s.largest_gap_s:.3g} s",
            )
        )
    if s.kind == "laser" and s.beams != ds.lasers[s.name].num_beams:
        expected = ds.lasers[s.name].num_beams
        out.append(_warning(s.name, source, None, f"{s.beams} beams, config says {expected}"))
    return out


def _session_problems(ds: Dataset, sensors: list[SensorReport]) -> list[Problem]:
    root = str(ds.root)
    out = [_warning(None, root, None, w) for w in ds.warnings]
    names = set(ds.sensors)
    if ds.info.kind == "calibration":
        missing = [n for n in ("cam0", "scan0") if n not in names]
        if missing:
            lacks = f"calibration session lacks {', '.join(missing)}"
            out.append(_warning(None, root, None, lacks))
    elif not ds.imus:
        out.append(_warning(None, root, None, "navigation session without an IMU"))
    spans = [s for s in sensors if s.t_first_ns is not None]
    if len(spans) > 1:
        start = max(s.t_first_ns for s in spans)  # type: ignore[type-var]
        end = min(s.t_last_ns for s in spans)  # type: ignore[type-var]
        if start > end:
            out.append(_warning(None, root, None, "the sensors' time spans do not overlap"))
    return out

"""Small real stages for the runner's tests (imported by name in worker processes).

They read a real native dataset through the real readers and write real files,
so that caching, resuming and fan-out are tested on the same code paths as the
pipeline's stages, without the cost of calibration or fusion.  ``scan_stats``
can pause mid-stage (having written part of its output into its work folder)
so that a test can kill the run right there.
"""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

import numpy as np
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.errors import CalibrationError, DatasetError
from hybridnav.datasets.open import open_dataset
from hybridnav.pipeline.config import RunConfig
from hybridnav.stages.contract import Stage, StageContext
from pydantic import BaseModel, ConfigDict


class _Config(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class CountConfig(_Config):
    """Config of ``count``."""

    record_pid: bool = False
    """Also write ``worker.txt`` with the process id (to see where a job ran)."""


class ScanStatsConfig(_Config):
    """Config of ``scan_stats``."""

    scale: float = 1.0
    """Factor applied to every mean range (changing it must invalidate the stage)."""
    pause_s: float = 0.0
    """Sleep this long after writing half of the output (for the kill tests) ..."""
    marker: Path | None = None
    """... if this file does not exist yet; it is created (holding the process id) when the
    pause starts, so that a test knows when and whom to kill, and a rerun does not pause."""


class SummaryConfig(_Config):
    """Config of ``summary``."""

    digits: int = 6


class CalOnlyConfig(_Config):
    """Config of ``calonly``."""


class SloppyConfig(_Config):
    """Config of ``sloppy``: which files it writes (its promise is ``figures/*.png``)."""

    write: tuple[str, ...] = ("figures/a.png",)


def open_toy(path: Path, config: RunConfig) -> Dataset:
    """The opener of the toy registry: the real ``open_dataset``, default options."""
    return open_dataset(path)


def _count(ctx: StageContext) -> None:
    counts: dict[str, int] = {}
    t_first, t_last = None, None
    for rec in ctx.dataset.stream():
        counts[rec.sensor] = counts.get(rec.sensor, 0) + 1
        t_first = rec.t_ns if t_first is None else t_first
        t_last = rec.t_ns
    (ctx.work_dir / "counts.json").write_text(json.dumps(counts, sort_keys=True) + "\n")
    if ctx.config.record_pid:  # type: ignore[attr-defined]
        (ctx.work_dir / "worker.txt").write_text(f"{os.getpid()}\n")
    if t_first is not None:
        ctx.data_duration_s = (t_last - t_first) * 1e-9
    ctx.notes.append(f"{sum(counts.values())} records")


def _scan_stats(ctx: StageContext) -> None:
    cfg = ctx.config
    assert isinstance(cfg, ScanStatsConfig)
    counts = json.loads((ctx.out_dir / "counts.json").read_text())
    scans = list(ctx.dataset.scans("scan0"))
    bar = ctx.progress(len(scans), "scans")
    lines = ["#timestamp [ns],mean_range [m]"]
    for k, scan in enumerate(scans):
        mean = float(np.nanmean(scan.ranges)) * cfg.scale if scan.valid.any() else float("nan")
        lines.append(f"{scan.t_ns},{mean:.9g}")
        bar.advance()
        if k == len(scans) // 2 and cfg.marker is not None and not cfg.marker.exists():
            partial = ctx.work_dir / "scan_stats.csv"
            partial.write_text("\n".join(lines) + "\n")
            cfg.marker.write_text(str(os.getpid()))
            time.sleep(cfg.pause_s)
    bar.close()
    if counts.get("scan0", 0) != len(scans):
        raise DatasetError(ctx.dataset.root, "scan count changed between stages")
    (ctx.work_dir / "scan_stats.csv").write_text("\n".join(lines) + "\n")
    (ctx.work_dir / "plots").mkdir()
    (ctx.work_dir / "plots" / "n.txt").write_text(f"{len(scans)}\n")


def _summary(ctx: StageContext) -> None:
    rows = (ctx.out_dir / "scan_stats.csv").read_text().splitlines()[1:]
    values = [float(r.split(",")[1]) for r in rows]
    digits = ctx.config.digits  # type: ignore[attr-defined]
    text = json.dumps({"scans": len(values), "mean": round(float(np.nanmean(values)), digits)})
    (ctx.work_dir / "summary.json").write_text(text + "\n")


def _calonly(ctx: StageContext) -> None:
    (ctx.work_dir / "cal.txt").write_text("calibration only\n")


def _sloppy(ctx: StageContext) -> None:
    for name in ctx.config.write:  # type: ignore[attr-defined]
        path = ctx.work_dir / name
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(name)


COUNT = Stage("count", ("calibration", "navigation"), (), ("counts.json",), _count, CountConfig)
SCAN_STATS = Stage(
    "scan_stats",
    ("calibration", "navigation"),
    ("count",),
    ("scan_stats.csv",),
    _scan_stats,
    ScanStatsConfig,
)
SUMMARY = Stage(
    "summary",
    ("calibration", "navigation"),
    ("scan_stats", "calonly"),
    ("summary.json",),
    _summary,
    SummaryConfig,
)
CALONLY = Stage("calonly", ("calibration",), ("count",), ("cal.txt",), _calonly, CalOnlyConfig)

REGISTRY = {
    "count": "toy_stages:COUNT",
    "scan_stats": "toy_stages:SCAN_STATS",
    "calonly": "toy_stages:CALONLY",
    "summary": "toy_stages:SUMMARY",
}
SLOPPY = Stage("sloppy", ("navigation",), ("count",), ("figures/*.png",), _sloppy, SloppyConfig)
SLOPPY_REGISTRY = {"count": "toy_stages:COUNT", "sloppy": "toy_stages:SLOPPY"}
OPENER = "toy_stages:open_toy"


def _untrusted(ctx: StageContext) -> None:
    raise CalibrationError("0 valid views: no trustworthy T_CL")


UNTRUSTED = Stage(
    "untrusted", ("calibration", "navigation"), ("count",), ("never.txt",), _untrusted,
    CalOnlyConfig,
)  # fmt: skip
UNTRUSTED_REGISTRY = {"count": "toy_stages:COUNT", "untrusted": "toy_stages:UNTRUSTED"}

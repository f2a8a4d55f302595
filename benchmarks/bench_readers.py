"""Reader throughput and streaming memory: the native reader and the bag reader against ``cat``.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.bench_readers [--minutes 60] [--bag-minutes 2]``

In one run (so that every ratio shares the machine's load):

* writes a long native session with ``NativeWriter`` (IMU 200 Hz, laser 40 Hz of
  1081 beams; ``--minutes`` long) into a temporary folder;
* times ``Dataset.stream()`` (every record, merged in time order) against
  ``cat`` of the same files to /dev/null, both with a warm page cache;
* exports a shorter session (``--bag-minutes``) as ROS 1, ROS 2 sqlite3 and
  MCAP bags with ``export_bag`` and times the bag reader on each, and on the
  real cartographer backpack bags when ``../shared/data/real`` is there;
* streams the long session in a fresh process, sampling its resident memory
  (``/proc/self/status``: private ``RssAnon`` and file-backed ``RssFile``,
  which holds the memory-mapped ``ranges.npy`` pages), and compares the peak
  with the size of the data.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from hybridnav.benchmarks.results import write_result
from hybridnav.datasets.bag_writer import export_bag
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.layout import DatasetInfo
from hybridnav.datasets.native import open_native
from hybridnav.datasets.native_writer import NativeWriter
from hybridnav.datasets.open import open_dataset
from hybridnav.datasets.sensors import ImuConfig, LaserConfig
from hybridnav.datasets.topics import BagOptions
from rich.console import Console
from rich.table import Table

BEAMS = 1081
REAL = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real"

LASER = LaserConfig(
    angle_min=-2.356, angle_increment=0.004363, num_beams=BEAMS, range_min=0.02,
    range_max=30.0, time_increment=2.5e-5, rate_hz=40.0,
)  # fmt: skip
IMU = ImuConfig(
    gyroscope_noise_density=1.7e-4, gyroscope_random_walk=1.9e-5,
    accelerometer_noise_density=2e-3, accelerometer_random_walk=3e-3, rate_hz=200.0,
)  # fmt: skip


def write_session(root: Path, minutes: float) -> Path:
    """A native navigation session of IMU and laser noise, ``minutes`` long, block by block."""
    rng = np.random.default_rng(0)
    t0 = 1_700_000_000_000_000_000
    with NativeWriter(root, DatasetInfo(name=root.name, kind="navigation")) as w:
        imu, laser = w.imu("imu0", IMU), w.laser("scan0", LASER)
        for block in range(int(np.ceil(minutes * 6))):  # 10 s blocks
            t_imu = t0 + (block * 2000 + np.arange(2000, dtype=np.int64)) * 5_000_000
            imu.write(t_imu, rng.normal(0, 0.1, (2000, 3)), rng.normal(0, 0.1, (2000, 3)) + 9.8)
            ranges = rng.uniform(0.5, 25.0, (400, BEAMS)).astype(np.float32)
            ranges[rng.random(ranges.shape) < 0.05] = np.nan
            for k in range(400):
                laser.write(t0 + (block * 400 + k) * 25_000_000 + 1, ranges[k])
    return root


def data_files(path: Path) -> list[Path]:
    """Every file a reader reads (a bag file, or every file of a folder)."""
    return [path] if path.is_file() else sorted(p for p in path.rglob("*") if p.is_file())


def time_cat(files: list[Path], repeats: int = 3) -> float:
    """Fastest of ``repeats`` runs of ``cat FILES > /dev/null`` (warm page cache)."""
    best = np.inf
    for _ in range(repeats):
        t = time.perf_counter()
        subprocess.run(["cat", *map(str, files)], stdout=subprocess.DEVNULL, check=True)
        best = min(best, time.perf_counter() - t)
    return best


def time_read(ds: Dataset, merged: bool) -> tuple[int, float]:
    """Records and seconds to read every record of ``ds``: merged in time order
    (``Dataset.stream``) or in one pass in source order (``Dataset.records_unordered``)."""
    t = time.perf_counter()
    n = sum(1 for _ in (ds.stream() if merged else ds.records_unordered()))
    return n, time.perf_counter() - t


def measure(label: str, path: Path, opener, rows: list[tuple[str, ...]]) -> dict[str, float]:
    """One table row: size, records, throughput merged and in one pass, and ``cat``;
    returns the same figures as numbers."""
    files = data_files(path)
    size_mb = sum(f.stat().st_size for f in files) / 1e6
    time_cat(files, repeats=1)
    n, merged = time_read(opener(path), merged=True)
    _, one_pass = time_read(opener(path), merged=False)
    cat = time_cat(files)
    rows.append(
        (label, f"{size_mb:.1f}", f"{n}", f"{n / merged:,.0f}", f"{size_mb / merged:.1f}",
         f"{n / one_pass:,.0f}", f"{size_mb / cat:,.0f}", f"{merged / cat:,.0f}x",
         f"{one_pass / cat:,.0f}x")
    )  # fmt: skip
    return {
        "size_mb": size_mb,
        "records": n,
        "records_per_s_merged": n / merged,
        "mb_per_s_merged": size_mb / merged,
        "records_per_s_one_pass": n / one_pass,
        "cat_mb_per_s": size_mb / cat,
        "merged_over_cat": merged / cat,
        "one_pass_over_cat": one_pass / cat,
    }


def _status_kb() -> dict[str, int]:
    out = {}
    for line in Path("/proc/self/status").read_text().splitlines():
        key, _, value = line.partition(":")
        if key in ("VmRSS", "RssAnon", "RssFile"):
            out[key] = int(value.split()[0])
    return out


def stream_child(root: Path) -> None:
    """(Child process) stream ``root`` and print the peak resident memory as JSON."""
    ds = open_native(root)
    base = _status_kb()
    peak = dict(base)
    for i, _ in enumerate(ds.stream()):
        if i % 5000 == 0:
            now = _status_kb()
            peak = {k: max(peak[k], now[k]) for k in peak}
    maxrss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(json.dumps({"base": base, "peak": peak, "maxrss_kb": maxrss}))


def memory_row(root: Path) -> dict:
    proc = subprocess.run(
        [sys.executable, "-m", "hybridnav.benchmarks.bench_readers", "--stream-child", str(root)],
        capture_output=True, text=True, check=True, cwd=Path(__file__).resolve().parents[1],
    )  # fmt: skip
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog="python -m hybridnav.benchmarks.bench_readers")
    parser.add_argument("--minutes", type=float, default=60.0, help="long native session")
    parser.add_argument("--bag-minutes", type=float, default=2.0, help="session exported to bags")
    parser.add_argument("--stream-child", type=Path, help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    if args.stream_child is not None:
        stream_child(args.stream_child)
        return 0
    console = Console()
    rows: list[tuple[str, ...]] = []
    throughput: dict[str, dict[str, float]] = {}
    with tempfile.TemporaryDirectory(prefix="bench_readers.") as tmp:
        tmp_path = Path(tmp)
        t = time.perf_counter()
        long = write_session(tmp_path / "long", args.minutes)
        took = time.perf_counter() - t
        console.print(f"wrote a {args.minutes:g} min native session in {took:.1f} s")
        label = f"native {args.minutes:g} min"
        throughput[label] = measure(label, long, open_native, rows)
        short = write_session(tmp_path / "short", args.bag_minutes)
        native_short = open_native(short)
        for storage in ("rosbag1", "sqlite3", "mcap"):
            path = tmp_path / ("short.bag" if storage == "rosbag1" else f"short_{storage}")
            export_bag(native_short, path, storage)
            label = f"{storage} {args.bag_minutes:g} min"
            throughput[label] = measure(label, path, open_dataset, rows)
        label = f"native {args.bag_minutes:g} min"
        throughput[label] = measure(label, short, open_native, rows)
        backpack = REAL / "cartographer-backpack-2d"
        if backpack.is_dir():
            options = BagOptions(extrinsics=backpack / "backpack_2d.urdf")
            for name in ("b0-tiny.bag", "b0-short.bag"):
                label = f"{name} (real, bz2)"
                throughput[label] = measure(label, backpack / name,
                                            lambda p: open_dataset(p, options), rows)  # fmt: skip
        else:
            console.print(f"real bags not found at {REAL}: skipped")
        memory = memory_row(long)
        data_mb = sum(f.stat().st_size for f in data_files(long)) / 1e6
    table = Table(title="read throughput (warm page cache; machine shared, figures under load)")
    columns = ("dataset", "MB", "records", "rec/s merged", "MB/s merged", "rec/s 1-pass",
               "cat MB/s", "merged/cat", "1-pass/cat")  # fmt: skip
    for column in columns:
        table.add_column(column, justify="left" if column == "dataset" else "right")
    for row in rows:
        table.add_row(*row)
    console.print(table)
    mem = Table(title=f"peak memory streaming the {args.minutes:g} min session ({data_mb:.0f} MB)")
    for column in ("figure", "MB", "share of data"):
        mem.add_column(column, justify="left" if column == "figure" else "right")
    for key, label in (("RssAnon", "private (RssAnon)"), ("RssFile", "file pages (RssFile)"),
                       ("VmRSS", "resident total (VmRSS)")):  # fmt: skip
        mb = memory["peak"][key] / 1024
        mem.add_row(f"peak {label}", f"{mb:.0f}", f"{mb / data_mb:.1%}")
    base = memory["base"]["VmRSS"] / 1024
    mem.add_row("resident after open, before streaming", f"{base:.0f}", f"{base / data_mb:.1%}")
    grow = memory["peak"]["VmRSS"] / 1024 - base
    mem.add_row("growth while streaming", f"{grow:.0f}", f"{grow / data_mb:.1%}")
    mem.add_row("ru_maxrss (whole child)", f"{memory['maxrss_kb'] / 1024:.0f}", "")
    console.print(mem)
    figures = {
        "throughput": throughput,
        "streaming_memory_mb": {
            "data_mb": data_mb,
            "resident_after_open": base,
            "peak_resident": memory["peak"]["VmRSS"] / 1024,
            "growth_while_streaming": grow,
            "peak_private": memory["peak"]["RssAnon"] / 1024,
            "peak_file_pages": memory["peak"]["RssFile"] / 1024,
        },
    }
    config = {"minutes": args.minutes, "bag_minutes": args.bag_minutes}
    console.print(f"result: {write_result('bench_readers', figures, config)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""Whole-run throughput: ``hybridnav run`` on simulated urban drives against the read floor.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.bench_throughput [--minutes 1 5]
[--data DIR] [--config FILE] [--out FILE]``

For every drive (urban scene, 640×480 camera at 10 Hz, both lasers at 40 Hz, 200 Hz
IMU; simulated into ``--data`` unless already there), in one process and one run so
that the ratios share the machine's load:

* the **read-and-decode floor**: every file of the dataset read once and every PNG
  decoded with ``cv2.imdecode``, in this process (wall and CPU seconds);
* ``hybridnav run`` (all stages, cold cache, ``--workers 1``) in a child process:
  wall and CPU seconds, peak RSS of the largest process, and each stage's cost from
  ``cost.csv`` (the report stage's from its manifest);
* the ratios: data duration over run time (× real time), run over floor (wall and CPU),
  each stage's share of the run's CPU, and CPU seconds per minute of data.

CPU seconds are the figures to compare on a shared machine (wall time grows with other
people's work; CPU time much less), so both are written.  The JSON result goes to
``benchmarks/results/bench_throughput.json``; 20 and 60 minutes are slow (the 60-minute
drive writes ~17 GB and takes most of an hour to simulate on 2 cores).
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from hybridnav.benchmarks import results

SIM_ARGS = ("--scene", "urban", "--seed", "3", "--vertical-laser", "--image-scale", "0.625")
"""640×480 camera (0.625 of 1024×768), both lasers; the rest at the simulator's defaults."""
RESULT = Path(__file__).parent / "results" / "bench_throughput.json"


def _exe(name: str) -> str:
    return str(Path(sys.executable).parent / name)


def _cpu_children() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def _cpu_self() -> float:
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def simulate(data: Path, minutes: float) -> Path:
    """The drive of ``minutes`` under ``data`` (simulated once, reused after)."""
    root = data / f"urban-{minutes:g}min"
    if not (root / "dataset.yaml").is_file():
        cmd = [_exe("hybridnav"), "simulate", "navigation", str(root), *SIM_ARGS]
        subprocess.run([*cmd, "--duration", str(60.0 * minutes)], check=True, capture_output=True)
    return root


def read_floor(root: Path) -> dict[str, float]:
    """Every file of ``root`` read once, every PNG decoded: wall and CPU seconds."""
    cpu0, t0 = _cpu_self(), time.perf_counter()
    files = images = size = 0
    for path in sorted(p for p in root.rglob("*") if p.is_file()):
        data = path.read_bytes()
        files += 1
        size += len(data)
        if path.suffix == ".png":
            if cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_UNCHANGED) is None:
                raise RuntimeError(f"{path}: not decodable")
            images += 1
    wall, cpu = time.perf_counter() - t0, _cpu_self() - cpu0
    return {"wall_s": wall, "cpu_s": cpu, "files": files, "images": images, "bytes": size}


def _stage_costs(out: Path) -> dict[str, dict[str, float]]:
    """Each stage's cost: ``cost.csv`` (stages before the report) and the report's manifest."""
    costs: dict[str, dict[str, float]] = {}
    with open(out / "cost.csv", newline="", encoding="utf-8") as fh:
        for row in csv.DictReader(fh):
            keys = ("wall_s", "cpu_s", "peak_rss_mb", "data_duration_s")
            costs[row["stage"]] = {k: float(row[k]) for k in keys}
    report = json.loads((out / ".manifests" / "report.json").read_text(encoding="utf-8"))
    costs["report"] = {k: float(report["cost"][k]) for k in ("wall_s", "cpu_s", "peak_rss_mb")}
    return costs


def run_pipeline(root: Path, out: Path, config: Path | None) -> dict[str, object]:
    """``hybridnav run`` on ``root`` (cold): wall, CPU, peak RSS and per-stage costs."""
    cmd = [_exe("hybridnav"), "run", str(root), "--out", str(out), "--workers", "1"]
    if config is not None:
        cmd += ["--config", str(config)]
    cpu0, t0 = _cpu_children(), time.perf_counter()
    subprocess.run(cmd, check=True, capture_output=True, env={**os.environ, "RERUN_ANALYTICS": "0"})
    wall, cpu = time.perf_counter() - t0, _cpu_children() - cpu0
    peak_mb = resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024.0
    return {"wall_s": wall, "cpu_s": cpu, "peak_rss_mb_any_child_so_far": peak_mb,
            "stages": _stage_costs(next(out.glob("*/cost.csv")).parent)}  # fmt: skip


def measure(root: Path, config: Path | None) -> dict[str, object]:
    """Floor and run of one drive, back to back, with the load average around them."""
    load0 = os.getloadavg()
    floor = read_floor(root)
    with tempfile.TemporaryDirectory(prefix="bench-throughput-") as out:
        run = run_pipeline(root, Path(out), config)
    stages = run["stages"]
    assert isinstance(stages, dict)
    duration = stages["ingest"]["data_duration_s"]
    stage_cpu = sum(s["cpu_s"] for s in stages.values())
    return {
        "data_duration_s": duration,
        "load_avg_before_after": [load0[0], os.getloadavg()[0]],
        "floor": floor,
        "run": run,
        "x_real_time_wall": duration / float(run["wall_s"]),  # type: ignore[arg-type]
        "x_real_time_cpu": duration / float(run["cpu_s"]),  # type: ignore[arg-type]
        "run_over_floor_wall": float(run["wall_s"]) / floor["wall_s"],  # type: ignore[arg-type]
        "run_over_floor_cpu": float(run["cpu_s"]) / floor["cpu_s"],  # type: ignore[arg-type]
        "stage_cpu_share": {n: s["cpu_s"] / stage_cpu for n, s in stages.items()},
        "cpu_s_per_data_minute": float(run["cpu_s"]) / (duration / 60.0),  # type: ignore[arg-type]
        "peak_stage_rss_mb": max(s["peak_rss_mb"] for s in stages.values()),
    }


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--minutes", type=float, nargs="+", default=[1.0, 5.0])
    parser.add_argument("--data", type=Path, default=None, help="simulated drives (kept)")
    parser.add_argument("--config", type=Path, default=None, help="run config")
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args()
    data = args.data or Path(tempfile.mkdtemp(prefix="bench-throughput-data-"))
    figures = {}
    for minutes in args.minutes:
        root = simulate(data, minutes)
        figures[f"{minutes:g}min"] = result = measure(root, args.config)
        print(json.dumps({f"{minutes:g}min": result}, indent=1), flush=True)
    if len(figures) > 1:
        per_min = [f["cpu_s_per_data_minute"] for f in figures.values()]
        figures["cpu_per_minute_spread"] = max(per_min) / min(per_min) - 1.0
    setup = {"sim": SIM_ARGS, "config": args.config and args.config.read_text()}
    results.write_result("bench_throughput", figures, setup, args.out.parent)
    if args.data is None:
        shutil.rmtree(data, ignore_errors=True)


if __name__ == "__main__":
    main()

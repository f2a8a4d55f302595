"""Cost of simulating navigation sessions: time over simulated time, and peak memory.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.bench_simulate [--quick] [--skip-long]
[--only speed|memory]``

Every case runs in its own child process (so that its peak RSS is its own),
writing into a temporary folder that is deleted afterwards:

* a 5-minute urban session with every default (640×480 camera at 10 Hz,
  laser at 40 Hz, IMU at 200 Hz), then the same at ``--image-scale 1`` (1024×768);
* the 60 s urban session the demo uses (``--image-scale 0.5``), goal < 30 s;
* a 60 s urban session with every default: its peak RSS against the 5-minute one
  (the camera's frames are written as they are rendered, so memory must not grow);
* IMU + laser only (``--camera-rate 0``) for 1, 5 and 60 minutes: the peak
  RSS must be flat (everything is streamed to disk as it is generated).

``--quick`` shortens every case (smoke test); ``--skip-long`` drops the hour.
The machine's load average is printed around every case: figures taken while
other work runs are slower than the machine can do.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from hybridnav.benchmarks.results import write_result


def _child(options: dict) -> None:
    """Run one simulation and print its cost as JSON (the parent parses the last line)."""
    from hybridnav.datasets.simulate.navigation import simulate_navigation
    from hybridnav.datasets.simulate.navigation_options import navigation_config

    out = Path(options.pop("out"))
    config = navigation_config(**options)
    wall, cpu = time.perf_counter(), time.process_time()
    simulate_navigation(config, out)
    wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
    size = sum(p.stat().st_size for p in out.rglob("*") if p.is_file())
    peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"wall_s": wall, "cpu_s": cpu, "peak_rss_mb": peak_mb, "bytes": size}))


CASES: dict[str, dict] = {}
"""Every case run in this process, by label: what ``_write`` records."""


def _write(args: argparse.Namespace) -> None:
    """The result file of this run (``bench_simulate_quick`` for ``--quick``)."""
    name = "bench_simulate_quick" if args.quick else "bench_simulate"
    config = {"quick": args.quick, "skip_long": args.skip_long, "only": args.only}
    print(f"result: {write_result(name, CASES, config)}")


def _run(label: str, options: dict) -> dict:
    tmp = Path(tempfile.mkdtemp(prefix="bench_simulate_"))
    try:
        load = os.getloadavg()[0]
        args = json.dumps({**options, "out": str(tmp / "session")})
        proc = subprocess.run(
            [sys.executable, "-m", "hybridnav.benchmarks.bench_simulate", "--child", args],
            capture_output=True,
            text=True,
            check=False,
        )
        if proc.returncode != 0:
            raise RuntimeError(f"{label} failed:\n{proc.stderr}")
        result = json.loads(proc.stdout.strip().splitlines()[-1])
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    result.update(label=label, load_before=load, load_after=os.getloadavg()[0])
    duration = options["duration_s"]
    CASES[label] = {
        **result,
        "simulated_s": duration,
        "wall_over_simulated": result["wall_s"] / duration,
    }
    print(
        f"{label:44s} {duration:7.0f} s simulated  wall {result['wall_s']:7.1f} s  "
        f"cpu {result['cpu_s']:7.1f} s  wall/sim {result['wall_s'] / duration:5.2f}  "
        f"peak RSS {result['peak_rss_mb']:6.0f} MB  out {result['bytes'] / 1e6:7.0f} MB  "
        f"load {result['load_before']:.1f}->{result['load_after']:.1f}",
        flush=True,
    )
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--quick", action="store_true", help="short cases only (smoke test)")
    parser.add_argument("--skip-long", action="store_true", help="skip the one-hour case")
    parser.add_argument("--only", choices=["speed", "memory"], help="run one group of cases")
    args = parser.parse_args()
    if args.child:
        _child(json.loads(args.child))
        return 0
    five = 60.0 if args.quick else 300.0
    print(f"cores: {os.cpu_count()}, load average at start: {os.getloadavg()}")
    if args.only != "memory":
        default = _run("urban, defaults (640x480 camera)", {"duration_s": five})
        full = _run("urban, --image-scale 1 (1024x768)", {"duration_s": five, "image_scale": 1.0})
        demo = _run(
            "urban 60 s, --image-scale 0.5 (demo)", {"duration_s": 60.0, "image_scale": 0.5}
        )
        minute = _run("urban 60 s, defaults", {"duration_s": 60.0})
        print("\nsummary")
        for r in (default, full):
            print(
                f"  {r['label']}: {r['wall_s'] / five:.2f} x real time wall, "
                f"{r['cpu_s'] / five:.2f} CPU-s per simulated s (goal < 1 wall on 2 cores)"
            )
        print(f"  demo session: {demo['wall_s']:.1f} s for 60 s (goal < 30 s)")
        print(
            f"  peak RSS with the default camera: {minute['peak_rss_mb']:.0f} MB for 60 s, "
            f"{default['peak_rss_mb']:.0f} MB for {five:g} s"
        )
    if args.only == "speed":
        _write(args)
        return 0
    memory = []
    for minutes in (1, 5) if args.quick or args.skip_long else (1, 5, 60):
        seconds = 60.0 * minutes / (5.0 if args.quick else 1.0)
        memory.append(
            _run(
                f"IMU + laser only, {seconds / 60:g} min",
                {"duration_s": seconds, "camera_rate_hz": 0.0},
            )
        )
    peaks = [r["peak_rss_mb"] for r in memory]
    if args.only == "memory":
        print("\nsummary")
    print(
        f"  peak RSS of IMU + laser sessions: {', '.join(f'{p:.0f} MB' for p in peaks)} "
        f"(growth {peaks[-1] - peaks[0]:+.0f} MB from shortest to longest)"
    )
    _write(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())

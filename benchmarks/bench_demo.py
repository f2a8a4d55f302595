"""``hybridnav demo`` wall time from an installed state, and the cost of every stage.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.bench_demo [--out DIR] [--keep]``

Runs the installed ``hybridnav demo`` in a fresh folder (as a user's first command),
measures its wall time and the CPU time of it and all its child processes, then
prints the cost the runner recorded for every stage of both sessions (wall, CPU,
peak memory, time over real time), the time left to simulation and start-up, and
the wall time of a second demo run on the same folder (everything cached), and
writes them with the demo's printed key figures to ``benchmarks/results/bench_demo.json``.  The
budget is 3 minutes on 2 cores; the machine's load average is printed beside it,
since wall time grows with other work on the machine and CPU time does not.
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
from hybridnav.pipeline.cli_demo import key_figures
from rich.console import Console
from rich.table import Table

BUDGET_S = 180.0
SESSIONS = ("demo-calibration", "demo-navigation")


def _children_cpu_s() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def run_demo(out: Path) -> tuple[float, float]:
    """Wall and CPU seconds of one ``hybridnav demo OUT``."""
    exe = Path(sys.executable).parent / "hybridnav"
    cpu0, t0 = _children_cpu_s(), time.perf_counter()
    subprocess.run(
        [str(exe), "demo", str(out)],
        check=True,
        capture_output=True,
        env={**os.environ, "RERUN_ANALYTICS": "0"},
    )
    return time.perf_counter() - t0, _children_cpu_s() - cpu0


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--out", type=Path, default=None, help="demo folder (default: a temp)")
    parser.add_argument("--keep", action="store_true", help="keep the demo folder")
    args = parser.parse_args()
    base = args.out or Path(tempfile.mkdtemp(prefix="bench-demo-"))
    out = base / "demo-out"
    shutil.rmtree(out, ignore_errors=True)
    console = Console()
    load = os.getloadavg()[0]
    wall, cpu = run_demo(out)
    cached_wall, _ = run_demo(out)
    table = Table(title="per-stage cost (runner manifests)")
    for col in ("session", "stage", "wall (s)", "CPU (s)", "peak RSS (MB)", "time / real time"):
        table.add_column(col, justify="right" if "(" in col or "/" in col else "left")
    stage_wall = 0.0
    stages: dict[str, dict[str, dict[str, float | None]]] = {}
    for session in SESSIONS:
        folder = out / session
        manifests = sorted((folder / ".manifests").glob("*.json"))
        for path in manifests:
            m = json.loads(path.read_text())
            c, d = m["cost"], m.get("data_duration_s")
            stage_wall += c["wall_s"]
            ratio = f"{c['wall_s'] / d:.3f}" if d else "–"
            stages.setdefault(session, {})[m["stage"]] = {
                **c,
                "time_over_real_time": c["wall_s"] / d if d else None,
            }
            table.add_row(
                session,
                m["stage"],
                f"{c['wall_s']:.2f}",
                f"{c['cpu_s']:.2f}",
                f"{c['peak_rss_mb']:.0f}",
                ratio,
            )
    console.print(table)
    console.print(
        f"demo wall time {wall:.1f} s (budget {BUDGET_S:.0f} s on 2 cores), "
        f"CPU {cpu:.1f} s over {os.cpu_count()} cores, load average {load:.1f} "
        "before the run"
    )
    rest = wall - stage_wall
    console.print(f"stages {stage_wall:.1f} s wall, simulation and start-up {rest:.1f} s")
    console.print(f"second run (datasets and every stage cached): {cached_wall:.1f} s")
    metrics = [json.loads((out / s / "metrics.json").read_text()) for s in SESSIONS]
    figures = {
        "key_figures": {label: value for label, value, _ in key_figures(*metrics, stage_wall)},
        "demo_wall_s": wall,
        "demo_cpu_s": cpu,
        "budget_s": BUDGET_S,
        "stages_wall_s": stage_wall,
        "simulation_and_startup_s": rest,
        "cached_rerun_wall_s": cached_wall,
        "load_average_before": load,
        "stages": stages,
    }
    path = write_result("bench_demo", figures, {"command": "hybridnav demo OUT"})
    console.print(f"result: {path}")
    if not args.keep and args.out is None:
        shutil.rmtree(base, ignore_errors=True)


if __name__ == "__main__":
    main()

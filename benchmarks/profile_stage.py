"""Profile one stage of one finished run in this process, with cProfile.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.profile_stage DATASET OUT STAGE
[--config FILE] [--calibration FILE] [--top N] [--stats FILE] [--work DIR] [--no-profile]``

``OUT/<dataset>/`` must hold the outputs of the stages before ``STAGE`` (a finished
``hybridnav run``); the stage writes into ``--work`` (default: a temporary folder), so
the run is left as it is.  Prints the wall and CPU time and the ``--top`` functions by
cumulative and by own CPU time.  The profiler's clock is the process's CPU time, so
that the shares hold on a loaded machine, where wall time mostly measures waiting
(docs/throughput.md).
"""

from __future__ import annotations

import argparse
import cProfile
import io
import os
import pstats
import tempfile
import time
from pathlib import Path

from hybridnav.pipeline.config import load_run_config, run_config_model
from hybridnav.pipeline.registry import STAGES, load_object
from hybridnav.stages.contract import StageContext
from hybridnav.stages.ingest import open_for_run


def _cpu_with_children() -> float:
    """CPU seconds of this process and its waited-for children (the report's figures)."""
    t = os.times()
    return t.user + t.system + t.children_user + t.children_system


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dataset", type=Path)
    parser.add_argument("out", type=Path, help="the OUT folder of a finished run")
    parser.add_argument("stage", choices=list(STAGES))
    parser.add_argument("--config", type=Path, default=None)
    parser.add_argument("--calibration", type=Path, default=None)
    parser.add_argument("--top", type=int, default=25)
    parser.add_argument("--stats", type=Path, default=None, help="write the pstats here")
    parser.add_argument("--work", type=Path, default=None, help="keep the outputs here")
    parser.add_argument(
        "--no-profile", action="store_true", help="only time it (no profiler overhead)"
    )
    args = parser.parse_args()
    stages = {name: load_object(spec) for name, spec in STAGES.items()}
    config = load_run_config(args.config, run_config_model(stages))
    ds = open_for_run(args.dataset, config)
    with tempfile.TemporaryDirectory(prefix=f"profile-{args.stage}-") as temp:
        work = args.work or Path(temp)
        work.mkdir(parents=True, exist_ok=True)
        ctx = StageContext(
            dataset=ds,
            out_dir=args.out / ds.name,
            work_dir=work,
            config=config.section(args.stage),
            calibration=args.calibration,
        )
        profile = cProfile.Profile(time.process_time)
        t0, cpu0, all0 = time.perf_counter(), time.process_time(), _cpu_with_children()
        if args.no_profile:
            stages[args.stage].run(ctx)
        else:
            profile.runcall(stages[args.stage].run, ctx)
        wall, cpu = time.perf_counter() - t0, time.process_time() - cpu0
        cpu_all = _cpu_with_children() - all0
    if args.stats is not None and not args.no_profile:
        profile.dump_stats(args.stats)
    load = os.getloadavg()[0]
    print(
        f"{args.stage} on {ds.name}: {wall:.2f} s wall, {cpu:.2f} s CPU in this process, "
        f"{cpu_all:.2f} s with its children (load {load:.1f})"
    )
    for key in () if args.no_profile else ("cumulative", "tottime"):
        text = io.StringIO()
        pstats.Stats(profile, stream=text).sort_stats(key).print_stats(args.top)
        print(text.getvalue())


if __name__ == "__main__":
    main()

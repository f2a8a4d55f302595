"""Fusion from any start: the same routes begun at rest, in motion, and mid-drive (issue 21).

Usage: ``.venv/bin/python -m hybridnav.benchmarks.bench_fuse_starts [--duration S]
[--scenes urban,corridor] [--seeds 101] [--offset S] [--sessions DIR]``

For every scene and seed, one route simulated three ways (default IMU and camera, GNSS
off, seeds no test uses): ``static`` (2 s standing first, today's default), ``moving``
(``--start moving``: speed and sway at the first sample) and ``mid`` (``--start-offset``:
the session cut ``--offset`` seconds into the moving drive, default 83.4 s — wherever that
falls: a turn, braking, a stop).  Each is fused through the stage with the true ``T_CL``,
and the table gives ATE after SE(3) alignment (% of distance; goal ≤ 0.5 %), IMU-only ATE
over fused (goal ≥ 100), the share of keyframes inside the 95 % NEES bound (goal ≥ 90 %),
the start condition the estimator chose, the trust verdict, and the initial roll, pitch
and speed against the truth — as the initialisation estimated them and as the whole solve
left the first keyframe (goals 0.3°, 0.2 m/s).  The worst case over the sessions is what
the summary line reports.  Sessions are simulated once into ``--sessions`` (default
``/tmp/hybridnav_bench_fuse_starts``) and reused while the simulator is unchanged.
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from hybridnav.benchmarks import results
from hybridnav.benchmarks.bench_fuse import _simulated

RESULT = Path(__file__).resolve().parent / "results" / "bench_fuse_starts.json"
STARTS = ("static", "moving", "mid")


def _session(root: Path, scene: str, start: str, duration: float, seed: int, offset: float):
    options: dict = {"scene": scene, "duration_s": duration, "seed": seed}
    if start == "moving":
        options["start"] = "moving"
    elif start == "mid":
        options.update(start="moving", start_offset_s=offset)
    name = f"{scene}_{start}_{duration:g}s_seed{seed}" + (
        f"_at{offset:g}" if start == "mid" else ""
    )
    return _simulated(root / name, **options)


def _fuse(dataset: Path, out: Path) -> dict:
    """The fuse stage on ``dataset`` with its true ``T_CL``: its metrics (or the error)."""
    from hybridnav.datasets.errors import FusionError
    from hybridnav.datasets.native import open_native
    from hybridnav.stages.contract import StageContext
    from hybridnav.stages.fuse import STAGE
    from hybridnav.stages.fuse.config import FuseConfig

    out.mkdir(parents=True, exist_ok=True)
    ctx = StageContext(
        dataset=open_native(dataset),
        out_dir=out,
        work_dir=out,
        config=FuseConfig(),
        calibration=dataset / "groundtruth" / "calibration.yaml",
    )
    t0 = time.perf_counter()
    try:
        STAGE.run(ctx)
    except FusionError as exc:
        return {"error": str(exc), "wall_s": time.perf_counter() - t0}
    metrics = json.loads((out / "fuse_metrics.json").read_text())
    metrics["wall_s"] = time.perf_counter() - t0
    return metrics


def _figures(m: dict) -> dict:
    if "error" in m:
        return {"status": "failed", "error": m["error"]}
    ev, init = m["evaluation"], m["initial_state"]
    return {
        "status": m["trust"]["status"],
        "reasons": m["trust"]["reasons"],
        "start": init["start"],
        "distance_m": ev["fused"]["distance_m"],
        "ate_se3_percent": ev["fused"]["ate_se3_percent"],
        "imu_only_over_fused_ate": ev["imu_only_over_fused_ate"],
        "nees_inside_95": ev["nees"]["fraction_inside_95"],
        "init_estimate": {k: init["quality"][k] for k in ("roll_deg", "pitch_deg", "speed_m_s")},
        "init_solved": init["solved"],
        "init_truth": init["truth"],
        "init_error": init["error"],
        "init_solved_error": init["solved_error"],
        "trust_signals": m["trust"]["signals"],
        "wall_s": round(m["wall_s"], 1),
    }


def _row(label: str, f: dict) -> None:
    if f["status"] == "failed":
        print(f"{label:<26} FAILED: {f['error']}")
        return
    e, s = f["init_error"], f["init_solved_error"]
    print(
        f"{label:<26} {f['start']:<12} {f['status']:<9} {f['ate_se3_percent']:7.3f} % "
        f"{f['imu_only_over_fused_ate']:8.0f}x {100 * f['nees_inside_95']:5.1f} %  "
        f"init Δroll {e['roll_deg']:.3f}° Δpitch {e['pitch_deg']:.3f}° Δv {e['speed_m_s']:.3f}"
        f"  solved {s['roll_deg']:.3f}° {s['pitch_deg']:.3f}° {s['speed_m_s']:.3f}"
    )


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=60.0)
    parser.add_argument("--scenes", default="urban,corridor")
    parser.add_argument("--seeds", default="101")
    parser.add_argument("--offset", type=float, default=83.4)
    parser.add_argument("--sessions", type=Path, default=Path("/tmp/hybridnav_bench_fuse_starts"))
    parser.add_argument(
        "--merge",
        action="store_true",
        help="keep the result file's other sessions (one scene at a time)",
    )
    args = parser.parse_args()
    args.sessions.mkdir(parents=True, exist_ok=True)
    figures: dict = {}
    print(
        f"{'session':<26} {'start':<12} {'status':<9} {'ATE SE3':>9} {'IMU/fused':>9} "
        f"{'NEES95':>7}  initial state errors (init; after the solve)"
    )
    for scene in args.scenes.split(","):
        for seed in (int(s) for s in args.seeds.split(",")):
            for start in STARTS:
                ds = _session(args.sessions, scene, start, args.duration, seed, args.offset)
                label = f"{scene} {start} seed {seed}"
                f = _figures(_fuse(ds, args.sessions / "out" / ds.name))
                figures[label] = f
                _row(label, f)
    if args.merge and RESULT.is_file():
        figures = {**json.loads(RESULT.read_text())["figures"]["sessions"], **figures}
    done = [f for f in figures.values() if f["status"] != "failed"]
    worst = {
        "failed": len(figures) - len(done),
        "not_ok": sum(f["status"] != "ok" for f in figures.values()),
        "ate_se3_percent": max((f["ate_se3_percent"] for f in done), default=None),
        "imu_only_over_fused_ate": min((f["imu_only_over_fused_ate"] for f in done), default=None),
        "nees_inside_95": min((f["nees_inside_95"] for f in done), default=None),
        "init_tilt_error_deg": max(
            (max(f["init_error"]["roll_deg"], f["init_error"]["pitch_deg"]) for f in done),
            default=None,
        ),
        "solved_tilt_error_deg": max(
            (
                max(f["init_solved_error"]["roll_deg"], f["init_solved_error"]["pitch_deg"])
                for f in done
            ),
            default=None,
        ),
        "init_speed_error_m_s": max((f["init_error"]["speed_m_s"] for f in done), default=None),
    }
    print("worst case:", json.dumps(worst))
    options = {k: str(v) for k, v in vars(args).items() if k not in ("sessions", "merge")}
    results.write_result("bench_fuse_starts", {"sessions": figures, "worst": worst}, options)
    print(f"wrote {RESULT}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

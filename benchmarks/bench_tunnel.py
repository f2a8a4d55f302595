"""Fusion in lane scenes where the laser sees no motion along the lane: what carries the axis.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.bench_tunnel [--sessions DIR]
[--duration S] [--only none,niches,curved_lamps] [--quick]``

Sessions (GNSS off, default IMU and camera, seeds no test uses): a straight
``tunnel`` with smooth walls (seed 9101), the straight tunnel with niches every
50 m (9102) and the ``curved_tunnel`` with lamps every 50 m (9103).  Each is
fused with the true ``T_CL`` as ``--calibration`` and every factor type, then
without the degeneracy analysis (``scan_matching.degenerate_ratio: null``, the
behaviour before issue 26), and (straight smooth tunnel) without hybrid,
bearing or scan-matching factors: the ablation that shows what carries the
motion along the axis.  Printed per run: ATE after SE(3) alignment (m and % of
the distance; goal ≤ 0.5 %), IMU-only ATE over the fused one (goal ≥ 30), the
degenerate matches and the directions dropped.  The figures go to
``benchmarks/results/bench_tunnel.json``.  Sessions are simulated on first use
into ``--sessions`` (default ``/tmp/hybridnav_bench_tunnel``) and reused.
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path

from hybridnav.benchmarks import results

SESSIONS = {
    "none": ("tunnel", "none", 9101),
    "niches": ("tunnel", "niches", 9102),
    "curved_lamps": ("curved_tunnel", "lamps", 9103),
}
"""Label -> scene, lane features, seed."""
CONFIGS = {
    "all": {},
    "no_degeneracy": {"scan_matching": {"degenerate_ratio": None}},
    "no_hybrid": {"factors": {"hybrid": False}},
    "no_bearing": {"factors": {"bearing": False}},
    "no_scan_matching": {"factors": {"scan_matching": False}},
}
CONFIGS_ALL = ("all", "no_degeneracy")
"""Configurations every session runs."""
ABLATED = ("none",)
"""Sessions run with every configuration; the others with ``all`` and ``no_degeneracy``."""
RESULT = Path(__file__).resolve().parent / "results" / "bench_tunnel.json"


def _session(root: Path, label: str, duration: float) -> Path:
    from hybridnav.datasets.simulate.navigation import simulate_navigation
    from hybridnav.datasets.simulate.navigation_options import navigation_config

    scene, features, seed = SESSIONS[label]
    path = root / f"{scene}_{features}_{duration:g}s_seed{seed}"
    if not path.is_dir():
        print(f"simulating {path.name} ...", flush=True)
        t0 = time.perf_counter()
        config = navigation_config(
            scene=scene, lane_features=features, duration_s=duration, seed=seed
        )
        simulate_navigation(config, path)
        print(f"  {time.perf_counter() - t0:.0f} s", flush=True)
    return path


def _fuse(dataset: Path, config: dict) -> dict:
    """The fuse stage on ``dataset`` with the true ``T_CL``; its ``fuse_metrics.json``."""
    from hybridnav.datasets.native import open_native
    from hybridnav.stages.contract import StageContext
    from hybridnav.stages.fuse import STAGE
    from hybridnav.stages.fuse.config import FuseConfig

    with tempfile.TemporaryDirectory(prefix="bench_tunnel_") as tmp:
        out = Path(tmp)
        ctx = StageContext(
            dataset=open_native(dataset),
            out_dir=out,
            work_dir=out,
            config=FuseConfig.model_validate(config),
            calibration=dataset / "groundtruth" / "calibration.yaml",
        )
        STAGE.run(ctx)
        return json.loads((out / "fuse_metrics.json").read_text())


def _figures(m: dict, wall_s: float) -> dict:
    ev = m["evaluation"]
    fused, imu = ev["fused"], ev["imu_only"]
    sm = m.get("scan_matching", {})
    return {
        "distance_m": fused["distance_m"],
        "ate_se3_m": fused["ate_se3"]["rmse"],
        "ate_se3_percent": fused["ate_se3_percent"],
        "imu_only_ate_se3_m": imu["ate_se3"]["rmse"],
        "imu_only_over_fused": ev["imu_only_over_fused_ate"],
        "factors": m["factors"],
        "scan_matches": sm.get("matches", 0),
        "degenerate_matches": sm.get("degenerate_matches", 0),
        "dropped_directions": sm.get("dropped_directions", {}),
        "degraded": m["degraded"],
        "wall_s": wall_s,
    }


def _print(label: str, f: dict) -> None:
    print(
        f"{label:34s} dist {f['distance_m']:6.0f} m  ATE {f['ate_se3_m']:8.3f} m = "
        f"{f['ate_se3_percent']:7.3f} %  IMU-only {f['imu_only_ate_se3_m']:8.1f} m "
        f"(x{f['imu_only_over_fused']:6.1f})  matches {f['scan_matches']:4d}, degenerate "
        f"{f['degenerate_matches']:4d}  factors {f['factors']}  {f['wall_s']:.0f} s",
        flush=True,
    )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sessions", type=Path, default=Path("/tmp/hybridnav_bench_tunnel"))
    parser.add_argument("--duration", type=float, default=120.0)
    parser.add_argument("--only", default=",".join(SESSIONS))
    parser.add_argument("--configs", default=",".join(CONFIGS))
    parser.add_argument("--quick", action="store_true", help="30 s sessions (a smoke test)")
    args = parser.parse_args()
    duration = 30.0 if args.quick else args.duration
    args.sessions.mkdir(parents=True, exist_ok=True)
    for label in args.only.split(","):
        path = _session(args.sessions, label, duration)
        names = [c for c in args.configs.split(",") if label in ABLATED or c in CONFIGS_ALL]
        for name in names:
            t0 = time.perf_counter()
            f = _figures(_fuse(path, CONFIGS[name]), time.perf_counter() - t0)
            _print(f"{path.name} {name}", f)
            _record(path.name, name, f)


def _record(session: str, name: str, f: dict) -> None:
    """Merge one run's figures into the result file (read just before writing: runs of
    different sessions may go at once)."""
    figures = json.loads(RESULT.read_text())["figures"] if RESULT.is_file() else {}
    figures.setdefault(session, {})[name] = f
    results.write_result("bench_tunnel", figures, CONFIGS, RESULT.parent)


if __name__ == "__main__":
    main()

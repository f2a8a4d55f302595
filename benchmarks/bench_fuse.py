"""Fuse stage: accuracy against truth, what each factor type contributes, speed and growth.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.bench_fuse [--sessions DIR] [--quick]
[--only accuracy,ablation,growth,kitti,backpack,ground,seeds]``

* accuracy: simulated 5-minute sessions (``--scene urban`` seed 9001 and
  ``--scene corridor`` seed 9002, default IMU grade and camera, GNSS off) fused with the
  true ``T_CL`` as ``--calibration``: ATE after SE(3) alignment as % of the
  distance (goal ≤ 0.5 %), the IMU-only ATE over the fused one (goal ≥ 100),
  the share of keyframes inside the 95 % NEES bound (goal ≥ 90 %), and the
  speed (data seconds per wall second, goal ≥ 10 on 2 cores).  The urban
  session is also fused with the nominal ``T_BS`` (no calibration).
* ablation: the urban session with each factor type switched off in turn.
* growth: the first 1, 2, 4, 8 and 16 minutes of one 16-minute urban session
  (``--image-scale 0.5``, seed 9003): wall time per minute of data (goal:
  flat within ±20 %) and peak RSS.
* kitti: gtsam's KITTI IMU + every 10th GPS fix: RMSE on the other nine
  (goal ≤ 0.8 m), then a 30 s GPS outage from 200 s and its drift.
* backpack: the real cartographer bag (IMU + horizontal laser): scan-matching
  residuals.
* ground: the ground factor off and on, on 60 s sessions simulated with the demo's
  options (vertical laser; urban seeds 1 = the demo's and 7, corridor seed 8): ATE,
  final error, height RMS and the map stage's mean distance to ``world.ply``.
* seeds: the demo's scenario (its simulation options) over urban seeds 1–7, once with
  the default IMU (EuRoC's ADIS16448 noise) and once with ``--imu-grade tactical``: the
  map's mean distance to ``world.ply``, the largest height and heading errors.  How far
  the demo's own figure (seed 1) is from what the same scenario gives on other draws,
  and how much of that is the IMU.

Sessions are simulated once into ``--sessions`` (default
``/tmp/hybridnav_bench_fuse``) and reused while the simulator's code is unchanged (the
folder names carry a digest of ``datasets/``).  Every fuse run is its own child
process, so its peak RSS is its own.  The machine's load average is printed
with every run: on a shared machine the times are slower than it can do.
``--quick`` uses 30 s sessions (a smoke test of the benchmark itself).
"""

from __future__ import annotations

import argparse
import hashlib
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from hybridnav.benchmarks.results import write_result
from scipy.spatial.transform import Rotation

SEEDS = {"urban": 9001, "corridor": 9002}
GROWTH_SEED = 9003
GROWTH_MINUTES = (1, 2, 4, 8, 16)
ABLATION = ("imu", "hybrid", "bearing", "scan_matching")
GROUND_SESSIONS = (("urban", 1), ("urban", 7), ("corridor", 8))
"""The demo's session (urban seed 1) and two more simulated with the demo's options."""
SCENARIO_SEEDS = range(1, 8)
SCENARIO_IMU_GRADES = ("adis16448", "tactical")
REAL = Path(__file__).resolve().parents[1] / ".." / "shared" / "data" / "real"


def _simulator_digest() -> str:
    """Hash of the code a simulated session comes from (``datasets/``: the simulator and
    the writers), so that a session cached by an older simulator is never reused."""
    root = Path(__file__).resolve().parents[1] / "datasets"
    digest = hashlib.sha256()
    for source in sorted(root.rglob("*.py")):
        digest.update(source.relative_to(root).as_posix().encode())
        digest.update(source.read_bytes())
    return digest.hexdigest()[:10]


def _simulated(path: Path, **options: object) -> Path:
    """The navigation session ``options`` describe, simulated on first use into ``path``
    suffixed with the simulator's digest."""
    from hybridnav.datasets.simulate.navigation import simulate_navigation
    from hybridnav.datasets.simulate.navigation_options import navigation_config

    path = path.with_name(f"{path.name}_sim{_simulator_digest()}")
    if not path.is_dir():
        print(f"simulating {path.name} (once; reused afterwards) ...", flush=True)
        t0 = time.perf_counter()
        simulate_navigation(navigation_config(**options), path)
        print(f"  {time.perf_counter() - t0:.0f} s", flush=True)
    return path


def _session(
    root: Path, scene: str, duration_s: float, seed: int, scale: float | None = None
) -> Path:
    """A simulated session, generated on first use (``scale`` None: the default camera)."""
    from hybridnav.datasets.simulate.navigation_options import NavigationSimConfig

    if scale is None:
        scale = NavigationSimConfig.model_fields["image_scale"].default
    return _simulated(
        root / f"{scene}_{duration_s:g}s_seed{seed}_scale{scale:g}",
        scene=scene,
        duration_s=duration_s,
        seed=seed,
        image_scale=scale,
    )


def _demo_like_session(root: Path, scene: str, seed: int, imu_grade: str | None = None) -> Path:
    """A 60 s session with the demo's simulation options (both lasers), made on first use
    (``imu_grade`` None: the simulator's default IMU)."""
    from hybridnav.pipeline.cli_demo import NAVIGATION_SIM

    options = {**NAVIGATION_SIM, "scene": scene, "seed": seed}
    name = f"demo_like_{scene}_seed{seed}"
    if imu_grade is not None:
        options["imu_grade"] = imu_grade
        name += f"_{imu_grade}"
    return _simulated(root / name, **options)


def _yaw(R: np.ndarray) -> np.ndarray:
    """Heading of rotation matrices (..., 3, 3), rad."""
    return np.arctan2(R[..., 1, 0], R[..., 0, 0])


def _map_figures(ctx, out: Path) -> dict:
    """Run the map stage (uncoloured) on the fuse output; the height RMS of the keyframes."""
    from hybridnav.stages.contract import StageContext
    from hybridnav.stages.map import STAGE as MAP
    from hybridnav.stages.map.config import MapConfig

    MAP.run(
        StageContext(
            dataset=ctx.dataset,
            out_dir=out,
            work_dir=out,
            config=MapConfig(color=False),
            calibration=ctx.calibration,
        )
    )
    m = json.loads((out / "map_metrics.json").read_text())
    est = np.loadtxt(out / "trajectory_fused.tum")
    t_ns = np.round(est[:, 0] * 1e9).astype(np.int64)
    truth = ctx.dataset.ground_truth.states.poses_at(t_ns)
    dz = est[:, 3] - truth[:, 2, 3]
    R = Rotation.from_quat(est[:, 4:8]).as_matrix()
    d_yaw = np.angle(np.exp(1j * (_yaw(R) - _yaw(truth[:, :3, :3]))))
    return {
        "map_mean_m": m["distance_to_world"]["mean_m"],
        "map_aligned_mean_m": m["distance_to_world_aligned"]["mean_m"],
        "height_rms_m": float(np.sqrt(np.mean(dz**2))),
        "height_max_m": float(np.abs(dz).max()),
        "heading_max_rad": float(np.abs(d_yaw).max()),
    }


def _child(options: dict) -> None:
    """Fuse one dataset and print cost and metrics as JSON (last line of stdout)."""
    from hybridnav.datasets.native import open_native
    from hybridnav.stages.contract import StageContext
    from hybridnav.stages.fuse import STAGE
    from hybridnav.stages.fuse.config import FuseConfig

    dataset = Path(options["dataset"])
    calibration = dataset / "groundtruth" / "calibration.yaml" if options["calibration"] else None
    with tempfile.TemporaryDirectory(prefix="bench_fuse_") as tmp:
        out = Path(tmp)
        ds = open_native(dataset)
        config = FuseConfig.model_validate(options.get("config", {}))
        ctx = StageContext(
            dataset=ds, out_dir=out, work_dir=out, config=config, calibration=calibration
        )
        wall, cpu = time.perf_counter(), time.process_time()
        STAGE.run(ctx)
        wall, cpu = time.perf_counter() - wall, time.process_time() - cpu
        metrics = json.loads((out / "fuse_metrics.json").read_text())
        if options.get("map"):
            metrics["map"] = _map_figures(ctx, out)
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
    print(json.dumps({"wall_s": wall, "cpu_s": cpu, "peak_rss_mb": peak, "metrics": metrics}))


def _fuse(
    dataset: Path, config: dict | None = None, calibration: bool = True, with_map: bool = False
) -> dict:
    load = os.getloadavg()[0]
    args = json.dumps(
        {
            "dataset": str(dataset),
            "config": config or {},
            "calibration": calibration,
            "map": with_map,
        }
    )
    proc = subprocess.run(
        [sys.executable, "-m", "hybridnav.benchmarks.bench_fuse", "--child", args],
        capture_output=True,
        text=True,
        check=False,
    )
    if proc.returncode != 0:
        raise RuntimeError(f"fuse of {dataset} failed:\n{proc.stderr[-3000:]}")
    result = json.loads(proc.stdout.strip().splitlines()[-1])
    result["load"] = (load, os.getloadavg()[0])
    return result


def _row(label: str, r: dict) -> dict:
    """Print one fuse run's line and return its figures."""
    m = r["metrics"]
    ev = m.get("evaluation", {})
    f, i = ev.get("fused", {}), ev.get("imu_only", {})
    nees = ev.get("nees") or {}
    duration = m["duration_s"]
    print(
        f"{label:34s} dist {f.get('distance_m', 0):6.0f} m  ATE {f['ate_se3']['rmse']:7.3f} m "
        f"= {f['ate_se3_percent']:6.3f} %  unaligned {f['ate_unaligned']['rmse']:7.3f} m  "
        f"IMU-only {i['ate_se3']['rmse']:9.1f} m (x{ev['imu_only_over_fused_ate']:7.0f})  "
        f"NEES in 95 %: {100 * (nees.get('fraction_inside_95') or 0):5.1f} %  "
        f"speed x{duration / r['wall_s']:5.1f} (cpu x{duration / r['cpu_s']:5.1f})  "
        f"RSS {r['peak_rss_mb']:5.0f} MB  load {r['load'][0]:.1f}->{r['load'][1]:.1f}",
        flush=True,
    )
    return {
        "distance_m": f.get("distance_m"),
        "ate_se3_m": f["ate_se3"]["rmse"],
        "ate_se3_percent": f["ate_se3_percent"],
        "ate_unaligned_m": f["ate_unaligned"]["rmse"],
        "imu_only_ate_m": i["ate_se3"]["rmse"],
        "imu_only_over_fused": ev["imu_only_over_fused_ate"],
        "nees_inside_95": nees.get("fraction_inside_95"),
        "speed_x_real_time": duration / r["wall_s"],
        "cpu_x_real_time": duration / r["cpu_s"],
        "peak_rss_mb": r["peak_rss_mb"],
        "load": r["load"],
    }


def accuracy(root: Path, duration: float) -> dict:
    print("\n-- accuracy (true T_CL as --calibration) --")
    figures = {}
    for scene, seed in SEEDS.items():
        r = _fuse(_session(root, scene, duration, seed))
        figures[f"{scene}_seed{seed}"] = _row(f"{scene} seed {seed}", r)
        print(
            f"   factor types used: {', '.join(r['metrics']['factor_types_used'])}; "
            f"counts {r['metrics']['factors']}; skipped {r['metrics']['skipped']}"
        )
    r = _fuse(_session(root, "urban", duration, SEEDS["urban"]), calibration=False)
    figures["urban_nominal_T_BS"] = _row("urban, nominal T_BS (no calib.)", r)
    return figures


def ablation(root: Path, duration: float) -> dict:
    print("\n-- ablation: urban, each factor type off in turn --")
    path = _session(root, "urban", duration, SEEDS["urban"])
    figures: dict = {"all": _row("all factors", _fuse(path))}
    for kind in ABLATION:
        try:
            figures[f"without_{kind}"] = _row(
                f"without {kind}", _fuse(path, {"factors": {kind: False}})
            )
        except RuntimeError as exc:
            reason = str(exc).strip().splitlines()[-1]
            figures[f"without_{kind}"] = {"failed": reason}
            print(f"without {kind:26s} fails: {reason}")
    return figures


def growth(root: Path, quick: bool) -> dict:
    print("\n-- growth: prefixes of one long session (image scale 0.5) --")
    minutes = (0.25, 0.5) if quick else GROWTH_MINUTES
    path = _session(root, "urban", 60.0 * max(minutes), GROWTH_SEED, 0.5)
    base = None
    figures = {}
    for m in minutes:
        r = _fuse(path, {"max_duration_s": 60.0 * m})
        per_min = r["wall_s"] / (r["metrics"]["duration_s"] / 60.0)
        base = per_min if base is None else base
        figures[f"{m:g}_min"] = {
            "wall_s": r["wall_s"],
            "wall_s_per_data_minute": per_min,
            "peak_rss_mb": r["peak_rss_mb"],
        }
        print(
            f"{m:5g} min: wall {r['wall_s']:6.1f} s  {per_min:5.2f} s per minute of data "
            f"({100 * (per_min / base - 1):+5.1f} % vs 1 min)  peak RSS {r['peak_rss_mb']:5.0f} MB"
            f"  load {r['load'][0]:.1f}->{r['load'][1]:.1f}",
            flush=True,
        )
    return figures


def kitti() -> dict:
    from hybridnav.stages.fuse.kitti_run import KITTI_CONFIG, fuse_kitti, with_outage

    print("\n-- KITTI (gtsam data): IMU + every 10th GPS fix --")
    t0 = time.perf_counter()
    _, m = fuse_kitti()
    figures = {"rmse_unused_m": m["rmse_unused_m"], "max_unused_m": m["max_unused_m"]}
    print(
        f"RMSE on the {m['fixes'] - m['used']} unused fixes: {m['rmse_unused_m']:.3f} m "
        f"(max {m['max_unused_m']:.2f} m; GTSAM's example: 0.81 m)  "
        f"{time.perf_counter() - t0:.1f} s"
    )
    _, m = fuse_kitti(with_outage(KITTI_CONFIG, 200.0, 30.0))
    (o,) = m["outages"]
    print(
        f"30 s GPS outage from 200 s: max error {o['max_error_m']:.2f} m, RMSE {o['rmse_m']:.2f} m"
        f" over its {o['fixes']} fixes (smoothed: both ends of the outage constrain it)"
    )
    figures["outage_30s"] = {"max_error_m": o["max_error_m"], "rmse_m": o["rmse_m"]}
    return figures


def backpack() -> dict:
    from hybridnav.datasets.open import open_dataset
    from hybridnav.datasets.topics import BagOptions
    from hybridnav.stages.contract import StageContext
    from hybridnav.stages.fuse import STAGE
    from hybridnav.stages.fuse.config import FuseConfig

    folder = REAL / "cartographer-backpack-2d"
    print("\n-- cartographer backpack bags (IMU + horizontal laser) --")
    figures: dict = {}
    if not folder.is_dir():
        print(f"skipped: {folder.resolve()} not found")
        return figures
    for bag in ("b0-tiny.bag", "b0-short.bag"):
        ds = open_dataset(folder / bag, BagOptions(extrinsics=folder / "backpack_2d.urdf"))
        with tempfile.TemporaryDirectory() as tmp:
            ctx = StageContext(
                dataset=ds, out_dir=Path(tmp), work_dir=Path(tmp), config=FuseConfig()
            )
            STAGE.run(ctx)
            m = json.loads((Path(tmp) / "fuse_metrics.json").read_text())
        sm = m["scan_matching"]
        if not sm["matches"]:
            print(f"{bag}: no scan match accepted; skipped: {m['skip_reasons']}")
            figures[bag] = {"matches": 0}
            continue
        figures[bag] = {
            "matches": sm["matches"],
            "residual_planar_translation_m": sm["residual_planar_translation_m"],
            "residual_yaw_deg": sm["residual_yaw_deg"],
        }
        print(
            f"{bag}: factors {m['factor_types_used']}, {sm['matches']} matches, ICP fitness "
            f"median {sm['icp_fitness']['median']:.2f}, point-to-plane RMSE median "
            f"{100 * sm['icp_point_to_plane_rmse_m']['median']:.1f} cm; residual vs optimised "
            f"trajectory: {100 * sm['residual_planar_translation_m']['median']:.1f} cm / "
            f"{sm['residual_yaw_deg']['median']:.2f}° median, "
            f"{100 * sm['residual_planar_translation_m']['p95']:.1f} cm / "
            f"{sm['residual_yaw_deg']['p95']:.2f}° p95"
        )
    return figures


def ground(root: Path) -> dict:
    """Ground factors on and off on 60 s sessions with a vertical laser (true T_CL)."""
    print("\n-- ground factors: 60 s sessions with the demo's options, without -> with --")
    figures = {}
    for scene, seed in GROUND_SESSIONS:
        path = _demo_like_session(root, scene, seed)
        rows = [_fuse(path, {"factors": {"ground": g}}, with_map=True) for g in (False, True)]
        ev = [r["metrics"]["evaluation"]["fused"] for r in rows]
        mp = [r["metrics"]["map"] for r in rows]
        figures[f"{scene}_seed{seed}"] = {
            label: {"ate_se3_m": e["ate_se3"]["rmse"], "final_error_m": e["final_error_m"], **p}
            for label, e, p in zip(("without", "with"), ev, mp, strict=True)
        }
        print(
            f"{scene} seed {seed:<4d} ATE {100 * ev[0]['ate_se3']['rmse']:5.2f} -> "
            f"{100 * ev[1]['ate_se3']['rmse']:5.2f} cm  final {ev[0]['final_error_m']:.3f} -> "
            f"{ev[1]['final_error_m']:.3f} m  height RMS {mp[0]['height_rms_m']:.3f} -> "
            f"{mp[1]['height_rms_m']:.3f} m  map {1000 * mp[0]['map_mean_m']:5.1f} -> "
            f"{1000 * mp[1]['map_mean_m']:5.1f} mm (aligned "
            f"{1000 * mp[0]['map_aligned_mean_m']:.1f} -> "
            f"{1000 * mp[1]['map_aligned_mean_m']:.1f})  ground factors "
            f"{rows[1]['metrics']['factors']['ground']}",
            flush=True,
        )
    return figures


def seeds(root: Path) -> dict:
    """The demo's scenario over seeds and two IMU grades (true T_CL, map uncoloured)."""
    print("\n-- the demo's scenario over urban seeds 1-7, per IMU grade (true T_CL) --")
    figures: dict = {}
    for grade in SCENARIO_IMU_GRADES:
        maps = []
        for seed in SCENARIO_SEEDS:
            path = _demo_like_session(root, "urban", seed, None if grade == "adis16448" else grade)
            r = _fuse(path, with_map=True)
            mp = r["metrics"]["map"]
            maps.append(mp["map_mean_m"])
            figures.setdefault(grade, {})[f"seed{seed}"] = mp
            print(
                f"{grade:9s} seed {seed}  map {1000 * mp['map_mean_m']:5.1f} mm (aligned "
                f"{1000 * mp['map_aligned_mean_m']:4.1f})  height max "
                f"{1000 * mp['height_max_m']:5.0f} mm  heading max "
                f"{1000 * mp['heading_max_rad']:4.2f} mrad",
                flush=True,
            )
        print(
            f"{grade:9s} map: median {1000 * np.median(maps):.1f} mm, "
            f"{sum(m <= 0.015 for m in maps)} of {len(maps)} within 15 mm",
            flush=True,
        )
        figures[grade]["map_median_m"] = float(np.median(maps))
    return figures


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--child", help=argparse.SUPPRESS)
    parser.add_argument("--sessions", type=Path, default=Path("/tmp/hybridnav_bench_fuse"))
    parser.add_argument("--quick", action="store_true", help="30 s sessions (smoke test)")
    parser.add_argument("--only", default="accuracy,ablation,growth,kitti,backpack,ground,seeds")
    args = parser.parse_args()
    if args.child:
        _child(json.loads(args.child))
        return 0
    args.sessions.mkdir(parents=True, exist_ok=True)
    duration = 30.0 if args.quick else 300.0
    print(
        f"machine: {os.cpu_count()} cores, load average {os.getloadavg()[0]:.1f} "
        "(shared with other work: times are upper bounds)"
    )
    parts = args.only.split(",")
    runs = {
        "kitti": kitti,
        "backpack": backpack,
        "accuracy": lambda: accuracy(args.sessions, duration),
        "ablation": lambda: ablation(args.sessions, duration),
        "growth": lambda: growth(args.sessions, args.quick),
        "ground": lambda: ground(args.sessions),
        "seeds": lambda: seeds(args.sessions),
    }
    figures = {part: run() for part, run in runs.items() if part in parts}
    # A partial run must not overwrite the full run's file.
    name = "bench_fuse_quick" if args.quick else "bench_fuse"
    if not args.quick and set(figures) != set(runs):
        name += "_" + "_".join(part for part in runs if part in figures)
    config = {"quick": args.quick, "only": sorted(figures), "duration_s": duration, **SEEDS}
    print(f"result: {write_result(name, figures, config)}")
    return 0


if __name__ == "__main__":
    sys.exit(main())

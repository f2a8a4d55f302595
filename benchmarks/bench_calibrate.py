"""The paper's calibration experiment on simulated sessions (Morozov et al. 2024, Table 1, Fig. 7).

For each stand (the modified ``morozov2024`` and the original ``hoang2014``)
and each view configuration (a session rendered once: stand poses, clean
images, clean ranges), the sensors' noise is drawn again and again and every
method calibrates each draw:

* laser noise (σ_r, default 10 mm) is new in every run; the rings are
  detected on ``--image-sets`` independent noisy renderings of the images and
  run k uses set k mod M (ring detection is the slow part);
* per stand and method: mean δ_t (eq. 10), mean rotation error, signed mean
  Δp23 and Δp_B3 (Table 1), the share of stand laser points the estimate
  projects inside the stand (detected) and outside (rejected) (Fig. 7), and
  for the joint method the covariance honesty: the RMS over runs of
  (error / reported σ) per tangent component (1 is honest);
* δ_t against the number of views used (the first n valid views);
* the time of a 30-view session through the whole stage (``--method all``).

Run: ``.venv/bin/python -m hybridnav.benchmarks.bench_calibrate [--quick]``.
"""

from __future__ import annotations

import argparse
import math
import os
import tempfile
import time
from collections import defaultdict
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hybridnav.benchmarks.results import write_result
from hybridnav.datasets.errors import CalibrationError
from hybridnav.datasets.groundtruth import FeaturePoints, GroundTruth
from hybridnav.datasets.native import open_native
from hybridnav.datasets.records import LaserScan
from hybridnav.datasets.simulate.calibration import (
    CalibrationSimConfig,
    CleanSession,
    feature_rows,
    noisy_views,
    render_session,
)
from hybridnav.datasets.simulate.calibration_writer import write_session
from hybridnav.datasets.simulate.stand_laser import noisy_ranges
from hybridnav.datasets.stands import Hoang2014Stand, Morozov2024Stand
from hybridnav.stages.calibrate import STAGE
from hybridnav.stages.calibrate.calibrate import calibrate_views
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.metrics import method_metrics
from hybridnav.stages.calibrate.observations import Rejected
from hybridnav.stages.calibrate.segmentation import average_scans, join_occluded, segment_scan
from hybridnav.stages.calibrate.views import RawView, observe_target
from hybridnav.stages.contract import StageContext

PAPER = {
    "delta_t_percent": {"morozov2024": 2.49, "hoang2014": 4.28},
    "dp23_m": {"morozov2024": 0.024, "hoang2014": -0.062},
    "dpB3_m": {"morozov2024": 0.035, "hoang2014": -0.086},
}
ALL_VIEWS = 1000
"""The last point of the views curve: every valid view of the run (about 18–20)."""
SEED_BASE = 7100
"""Benchmark seeds (7100+): no test uses them (tests use 4242xx)."""


@dataclass(frozen=True)
class Setup:
    stand: str
    config_index: int
    session: CleanSession
    targets: list[list[tuple[object | None, str | None]]]
    """Per image-noise set, per view: (TargetObservation, None) or (None, reason)."""


def render(stand_name: str, index: int, views: int, scans: int, image_sets: int) -> Setup:
    stand = Morozov2024Stand() if stand_name == "morozov2024" else Hoang2014Stand()
    seed = SEED_BASE + 10 * index + (0 if stand_name == "morozov2024" else 5)
    cfg = CalibrationSimConfig(
        stand=stand, views=views, seed=seed, scans_per_view=scans, invalid_fraction=0.2
    )
    session = render_session(cfg)
    config = CalibrateConfig()
    sets = []
    for m in range(image_sets):
        row = []
        for nv in noisy_views(session, noise_seed=seed * 1000 + m):
            try:
                row.append((observe_target(nv.image, session.camera, stand, config), None))
            except Rejected as exc:
                row.append((None, str(exc)))
        sets.append(row)
    return Setup(stand_name, index, session, sets)


def raw_views(setup: Setup, run: int, sigma: float, config: CalibrateConfig) -> list[RawView]:
    """The views of one Monte Carlo run: image-noise set ``run mod M``, fresh laser noise."""
    s = setup.session
    rng = np.random.default_rng([SEED_BASE, setup.config_index, run])
    targets = setup.targets[run % len(setup.targets)]
    out = []
    for i, (view, (target, reason)) in enumerate(zip(s.views, targets, strict=True)):
        scans = [
            LaserScan(
                t,
                noisy_ranges(view.ranges, s.laser, sigma, rng),
                s.laser.angle_min,
                s.laser.angle_increment,
            )
            for t in s.scan_times_ns(view)
        ]
        scan = average_scans(scans, sigma)
        segs = tuple(
            join_occluded(scan, segment_scan(scan, config.laser_settings), config.laser_settings)
        )
        out.append(RawView(view.t_ns, i, len(scans), target, reason, scan, segs))  # type: ignore[arg-type]
    return out


def truth_of(session: CleanSession) -> GroundTruth:
    p_L, p_O, dist = feature_rows(session)
    t = np.array([v.t_ns for v in session.views], dtype=np.int64)
    return GroundTruth(
        T_C_L=session.T_C_L, features=FeaturePoints(t, p_L, p_O, dist[:, 0], dist[:, 1], dist[:, 2])
    )


def monte_carlo(
    setup: Setup,
    runs: int,
    sigma: float,
    config: CalibrateConfig,
    counts: list[int],
    count_runs: int,
):
    """Figures of every run and method; and δ_t per number of views on the first runs."""
    s = setup.session
    truth = truth_of(s)
    guess = s.laser.T_BS
    per_method: dict[str, list[dict]] = defaultdict(list)
    by_count: dict[tuple[str, int], list[float]] = defaultdict(list)
    failures: dict[str, int] = defaultdict(int)
    for run in range(runs):
        raw = raw_views(setup, run, sigma, config)
        try:
            result = calibrate_views(raw, s.config.stand, s.camera.K, guess, config)
        except CalibrationError:
            failures["all"] += 1
            continue
        for m, res in result.results.items():
            per_method[m].append(
                method_metrics(res, result.views, s.config.stand, s.camera.K, truth)
            )
        for m in result.failures:
            failures[m] += 1
        if run < count_runs:
            valid = [rv for rv, v in zip(raw, result.views, strict=True) if v.valid]
            for n in counts:
                try:
                    sub = calibrate_views(valid[:n], s.config.stand, s.camera.K, guess, config)
                except CalibrationError:
                    continue
                for m, res in sub.results.items():
                    err = method_metrics(res, sub.views, s.config.stand, s.camera.K, truth)
                    by_count[(m, n)].append(err["delta_t_percent"])
    return per_method, by_count, failures


def _mean(rows: list[dict], key: str) -> float:
    vals = [r[key] for r in rows if r.get(key) is not None]
    return float(np.mean(vals)) if vals else math.nan


def summarise(per_method: dict[str, list[dict]]) -> dict[str, dict[str, float]]:
    out = {}
    for m, rows in per_method.items():
        det = sum(r["laser_points_detected"] for r in rows)
        rej = sum(r["laser_points_rejected"] for r in rows)
        ratio = np.array([r["error_over_sigma"] for r in rows])
        out[m] = {
            "runs": len(rows),
            "delta_t_percent": _mean(rows, "delta_t_percent"),
            "rotation_error_deg": _mean(rows, "rotation_error_deg"),
            "translation_error_mm": _mean(rows, "translation_error_mm"),
            "dp23_m": _mean(rows, "dp23_mean_m"),
            "dpB3_m": _mean(rows, "dpB3_mean_m"),
            "views_used": _mean(rows, "views_used"),
            "detected_percent": 100.0 * det / max(det + rej, 1),
            "honesty_rms": np.sqrt(np.mean(ratio**2, axis=0)).tolist() if len(ratio) else [],
        }
    return out


def time_full_stage(views: int) -> tuple[float, float, int]:
    """Wall and CPU time of the calibrate stage (--method all, outputs included) on a session."""
    cfg = CalibrationSimConfig(
        stand=Morozov2024Stand(), views=views, seed=SEED_BASE + 99, invalid_fraction=0.2
    )
    with tempfile.TemporaryDirectory() as tmp:
        path = write_session(render_session(cfg), Path(tmp) / "speed")
        ds = open_native(path)
        out = Path(tmp) / "out"
        out.mkdir()
        ctx = StageContext(dataset=ds, out_dir=out, work_dir=out, config=CalibrateConfig())
        t0, c0 = time.perf_counter(), time.process_time()
        STAGE.run(ctx)
        wall, cpu = time.perf_counter() - t0, time.process_time() - c0
        return wall, cpu, len(list((out / "overlays").glob("*.png")))


def main() -> None:
    parser = argparse.ArgumentParser(
        prog="python -m hybridnav.benchmarks.bench_calibrate", description=__doc__
    )
    parser.add_argument(
        "--quick", action="store_true", help="1 configuration, 10 runs, 2 image sets"
    )
    parser.add_argument("--runs", type=int, default=None, help="Monte Carlo runs per configuration")
    parser.add_argument("--configs", type=int, default=None, help="view configurations per stand")
    parser.add_argument("--range-sigma", type=float, default=0.01)
    args = parser.parse_args()
    runs = args.runs or (10 if args.quick else 100)
    configs = args.configs or (1 if args.quick else 2)
    image_sets = 2 if args.quick else 6
    count_runs = 2 if args.quick else 5
    views, scans = 25, 10  # 20 valid views (invalid_fraction 0.2), 10 scans each
    counts = [4, 8, 12, 16, ALL_VIEWS]
    config = CalibrateConfig(overlays=False)
    t_start = time.perf_counter()
    results: dict[str, dict] = {}
    curves: dict[str, dict] = {}
    for stand in ("morozov2024", "hoang2014"):
        merged: dict[str, list[dict]] = defaultdict(list)
        merged_counts: dict[tuple[str, int], list[float]] = defaultdict(list)
        fails: dict[str, int] = defaultdict(int)
        for c in range(configs):
            t0 = time.perf_counter()
            setup = render(stand, c, views, scans, image_sets)
            t1 = time.perf_counter()
            pm, bc, fl = monte_carlo(setup, runs, args.range_sigma, config, counts, count_runs)
            took = time.perf_counter() - t1
            print(
                f"{stand} config {c}: render + {image_sets} ring sets {t1 - t0:.0f} s, "
                f"{runs} runs {took:.0f} s, failures {dict(fl)}",
                flush=True,
            )
            for m, rows in pm.items():
                merged[m].extend(rows)
            for k, v in bc.items():
                merged_counts[k].extend(v)
            for k, v in fl.items():
                fails[k] += v
        results[stand] = summarise(merged)
        curves[stand] = {
            f"{m}@{n}": 100.0 * float(np.mean(v)) for (m, n), v in sorted(merged_counts.items())
        }
    print_tables(results, curves, args.range_sigma, runs, configs)
    load = os.getloadavg()[0]
    wall, cpu, n30 = time_full_stage(30)
    print(
        f"\nspeed: a 30-view session through the calibrate stage (--method all, {n30} overlays): "
        f"{wall:.1f} s wall, {cpu:.1f} s CPU (target ≤ 10 s on 2 cores); load average "
        f"{load:.1f} on {os.cpu_count()} cores while measuring"
    )
    total = time.perf_counter() - t_start
    print(f"benchmark wall time {total:.0f} s")
    figures = {
        "methods": results,
        "paper": PAPER,
        "delta_t_percent_by_views": curves,
        "speed_30_views": {"wall_s": wall, "cpu_s": cpu, "overlays": n30, "load": load},
        "benchmark_wall_s": total,
    }
    config_record = {
        "runs": runs,
        "configs": configs,
        "image_sets": image_sets,
        "range_sigma_m": args.range_sigma,
        "views": views,
        "scans_per_view": scans,
        "seed_base": SEED_BASE,
    }
    print(f"result: {write_result('bench_calibrate', figures, config_record)}")


def print_tables(results: dict, curves: dict, sigma: float, runs: int, configs: int) -> None:
    print(
        f"\nMonte Carlo: {configs} view configuration(s) × {runs} noise draws per stand, "
        f"σ_r = {1000 * sigma:.0f} mm, 20 valid views of 25, 10 scans per view"
    )
    cols = ("stand", "method", "runs", "δ_t %", "paper", "rot °", "Δt mm")
    cols += ("Δp23 m", "paper", "ΔpB3 m", "paper", "det %", "used")
    widths = (12, 8, 4, 7, 6, 7, 7, 8, 7, 8, 7, 6, 5)
    pairs = enumerate(zip(cols, widths, strict=True))
    head = " ".join(f"{c:<{w}}" if i < 2 else f"{c:>{w}}" for i, (c, w) in pairs)
    print(head)
    print("-" * len(head))
    for stand, methods in results.items():
        for m, r in methods.items():
            vals = (
                r["runs"], r["delta_t_percent"], PAPER["delta_t_percent"][stand],
                r["rotation_error_deg"], r["translation_error_mm"], r["dp23_m"],
                PAPER["dp23_m"][stand], r["dpB3_m"], PAPER["dpB3_m"][stand],
                r["detected_percent"], r["views_used"],
            )  # fmt: skip
            fmts = ("d", ".2f", ".2f", ".3f", ".2f", ".4f", ".3f", ".4f", ".3f", ".1f", ".1f")
            cells = [f"{v:>{w}{f}}" for v, w, f in zip(vals, widths[2:], fmts, strict=True)]
            print(f"{stand:<12} {m:<8} " + " ".join(cells))
    print(
        "\npaper's figures (its own simulation): δ_t 2.49 % (modified stand) vs 4.28 % "
        "(original); Δp23 0.024 / −0.062 m; ΔpB3 0.035 / −0.086 m (modified / original)"
    )
    for stand, methods in results.items():
        if "joint" in methods:
            h = " ".join(f"{x:.2f}" for x in methods["joint"]["honesty_rms"])
            print(
                f"joint covariance honesty on {stand}: RMS(error/σ) per component "
                f"(rx ry rz tx ty tz) = {h}   (honest: 0.5 … 2)"
            )
    print("\nδ_t (%) against the number of valid views used:")
    for stand, curve in curves.items():
        by_method: dict[str, list[str]] = defaultdict(list)
        for key, val in curve.items():
            m, n = key.split("@")
            by_method[m].append(f"{'all' if int(n) == ALL_VIEWS else n}: {val:.2f}")
        for m, pts in by_method.items():
            print(f"  {stand:<12} {m:<8} " + "  ".join(pts))


if __name__ == "__main__":
    main()

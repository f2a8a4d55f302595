"""Robustness matrix of the calibration: every laser model × stand × seed (issue 22 item 5).

A calibration tuned on one simulated laser is only as good as its worst plausible
laser.  Each (stand, seed) session is rendered once (poses and images do not depend on
the laser model, ``calibration.recast_laser``), its rings detected once, and then seen by
every laser model of ``LASER_MODELS``: thin beams, jittered beam angles, first / last /
strongest echoes, mixed returns half the time, a wide footprint, and a range bias with
noise growing with range.  Every cell calibrates with ``--method all`` and reports, per
method, mean δ_t, mean rotation error and RMS(error/σ) over its seeds (all six tangent
components pooled), with the view bootstrap beside the formal σ; then the worst cell.
The paper's method and Hoang's stand against the paper's own 2.49 % and 4.28 %.

Seeds 7300+ (no test uses them).  Run:
``nice -n 10 .venv/bin/python -m hybridnav.benchmarks.bench_calibrate_matrix [--quick]``;
writes ``benchmarks/results/bench_calibrate_matrix.json``.
"""

from __future__ import annotations

import argparse
import time
from collections import defaultdict
from pathlib import Path

import numpy as np
from hybridnav.benchmarks import results
from hybridnav.benchmarks.bench_calibrate import PAPER, truth_of
from hybridnav.datasets.errors import CalibrationError
from hybridnav.datasets.records import LaserScan
from hybridnav.datasets.simulate.calibration import (
    CalibrationSimConfig,
    CleanSession,
    noisy_views,
    recast_laser,
    render_session,
)
from hybridnav.datasets.simulate.laser_model import LaserModel
from hybridnav.datasets.stands import Hoang2014Stand, Morozov2024Stand
from hybridnav.stages.calibrate.calibrate import calibrate_views
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.metrics import method_metrics
from hybridnav.stages.calibrate.observations import Rejected
from hybridnav.stages.calibrate.segmentation import average_scans, join_occluded, segment_scan
from hybridnav.stages.calibrate.views import RawView, observe_target

SEED_BASE = 7300
"""Matrix seeds (7300+): no test and no other benchmark uses them."""
LASER_MODELS: dict[str, tuple[int, LaserModel]] = {
    "default": (9, LaserModel()),
    "thin": (1, LaserModel()),
    "thin-jitter": (1, LaserModel(angle_jitter=0.5)),
    "first-echo": (9, LaserModel(edge_response="first")),
    "last-echo": (9, LaserModel(edge_response="last")),
    "strongest": (9, LaserModel(edge_response="strongest")),
    "mixed-50%": (9, LaserModel(edge_response="mixed", mixed_probability=0.5)),
    "wide-3x": (15, LaserModel(divergence_increments=3.0)),
    "biased": (
        9,
        LaserModel(reflectance_bias_m=0.01, incidence_bias_m=0.01, range_noise_per_m=0.002),
    ),
}
"""Laser models of the matrix: (sub-rays per beam, model)."""
STANDS = {"morozov2024": Morozov2024Stand, "hoang2014": Hoang2014Stand}
TARGETS = {"delta_t_percent": 1.0, "rotation_error_deg": 0.1, "ratio_rms": (0.5, 2.0)}
"""Issue 22's targets for ``joint`` on morozov2024, in every laser-model cell."""
PAPER_METHOD = {
    "paper": PAPER["delta_t_percent"]["morozov2024"],
    "hoang": PAPER["delta_t_percent"]["hoang2014"],
}
"""The paper's own δ_t (%) of its method (modified stand) and of Hoang's (original stand)."""
VIEWS, SCANS = 20, 10
"""Views per session (a fifth invalid on purpose) and scans per view."""
RESULT = Path(__file__).parent / "results" / "bench_calibrate_matrix.json"


def render(stand: str, seed: int, views: int, scans: int) -> tuple[CleanSession, list]:
    """The session (default laser) and its ring detections (one noisy image set)."""
    cfg = CalibrationSimConfig(
        stand=STANDS[stand](), views=views, seed=seed, scans_per_view=scans, invalid_fraction=0.2
    )
    session = render_session(cfg)
    config = CalibrateConfig()
    targets = []
    for nv in noisy_views(session):
        try:
            targets.append((observe_target(nv.image, session.camera, cfg.stand, config), None))
        except Rejected as exc:
            targets.append((None, str(exc)))
    return session, targets


def raw_views(session: CleanSession, targets: list, config: CalibrateConfig) -> list[RawView]:
    """The session's views with the laser model's noisy scans, segmented."""
    out = []
    sigma = session.config.noise.range_sigma
    for i, (view, nv, (target, reason)) in enumerate(
        zip(session.views, noisy_views(session, images=False), targets, strict=True)
    ):
        scans = [
            LaserScan(t, r, session.laser.angle_min, session.laser.angle_increment)
            for t, r in zip(session.scan_times_ns(view), nv.scans, strict=True)
        ]
        scan = average_scans(scans, sigma)
        ls = config.laser_settings
        segs = tuple(join_occluded(scan, segment_scan(scan, ls), ls))
        out.append(RawView(view.t_ns, i, len(scans), target, reason, scan, segs))
    return out


def run_cell(session: CleanSession, targets: list, config: CalibrateConfig) -> dict:
    """Every method's figures on one session (and the joint bootstrap when configured)."""
    truth = truth_of(session)
    stand = session.config.stand
    raw = raw_views(session, targets, config)
    try:
        run = calibrate_views(raw, stand, session.camera.K, session.laser.T_BS, config)
    except CalibrationError as exc:
        return {"failed": str(exc)}
    out: dict = {"methods": {}, "failures": dict(run.failures)}
    for m, res in run.results.items():
        out["methods"][m] = method_metrics(res, run.views, stand, session.camera.K, truth)
    joint = run.results.get("joint")
    if joint is not None and joint.honest_sigma is not None:
        out["honest_sigma"] = joint.honest_sigma.as_dict()
    if run.edge_response is not None:
        out["edge_response"] = run.edge_response.as_dict()
    joint = run.results.get("joint")
    if joint is not None and joint.edge_offset is not None:
        out["edge_offset_increments"] = list(joint.edge_offset)
    return out


def summarise(rows: list[dict]) -> dict[str, dict]:
    """Per method: mean δ_t (%), mean rotation error, RMS(error/σ) pooled, failures."""
    by: dict[str, list[dict]] = defaultdict(list)
    failed = 0
    for r in rows:
        if "failed" in r:
            failed += 1
            continue
        for m, met in r["methods"].items():
            by[m].append(met)
    out = {}
    for m, mets in by.items():
        ratio = np.array([x["error_over_sigma"] for x in mets])
        out[m] = {
            "runs": len(mets),
            "delta_t_percent": float(np.mean([x["delta_t_percent"] for x in mets])),
            "delta_t_max_percent": float(np.max([x["delta_t_percent"] for x in mets])),
            "rotation_error_deg": float(np.mean([x["rotation_error_deg"] for x in mets])),
            "ratio_rms": float(np.sqrt(np.mean(ratio**2))),
            "ratio_rms_per_component": np.sqrt(np.mean(ratio**2, axis=0)).tolist(),
        }
    out["_failed_sessions"] = {"count": failed}
    return out


def main() -> None:
    parser = argparse.ArgumentParser(
        prog="python -m hybridnav.benchmarks.bench_calibrate_matrix", description=__doc__
    )
    parser.add_argument("--quick", action="store_true", help="morozov2024 only, 1 seed")
    parser.add_argument("--seeds", type=int, default=None, help="seeds per stand (default 3)")
    parser.add_argument("--stands", nargs="*", default=None, choices=sorted(STANDS))
    parser.add_argument("--models", nargs="*", default=None, choices=list(LASER_MODELS))
    parser.add_argument(
        "--bootstrap", type=int, default=None, help="joint view resamples (default: config's)"
    )
    parser.add_argument("--out", type=Path, default=RESULT)
    args = parser.parse_args()
    seeds = args.seeds or (1 if args.quick else 3)
    stands = args.stands or (["morozov2024"] if args.quick else list(STANDS))
    models = args.models or list(LASER_MODELS)
    config = CalibrateConfig(overlays=False)
    if args.bootstrap is not None:
        config = config.model_copy(update={"bootstrap": args.bootstrap})
    t_start = time.perf_counter()
    cells: dict[str, dict[str, list[dict]]] = defaultdict(lambda: defaultdict(list))
    for stand in stands:
        for k in range(seeds):
            seed = SEED_BASE + 10 * k + (0 if stand == "morozov2024" else 5)
            t0 = time.perf_counter()
            base, targets = render(stand, seed, VIEWS, SCANS)
            print(f"{stand} seed {seed}: rendered in {time.perf_counter() - t0:.0f} s", flush=True)
            for name in models:
                subrays, model = LASER_MODELS[name]
                session = recast_laser(base, model, subrays)
                t1 = time.perf_counter()
                row = run_cell(session, targets, config)
                cells[stand][name].append(row)
                joint = row.get("methods", {}).get("joint")
                hs = row.get("honest_sigma") or {}
                what = (
                    f"joint δ_t {joint['delta_t_percent']:.2f} %, rot "
                    f"{joint['rotation_error_deg']:.3f}°, err/σ "
                    + " ".join(f"{x:+.1f}" for x in joint["error_over_sigma"])
                    if joint
                    else row.get("failed", "joint failed")
                )
                er = row.get("edge_response", {})
                off = row.get("edge_offset_increments")
                what += f"  [{er.get('model')} share {er.get('mixed_share')}"
                what += f" offset {off[0]:+.2f}±{off[1]:.2f}]" if off else "]"
                if hs.get("bootstrap_over_formal"):
                    what += " boot/formal " + " ".join(
                        f"{x:.1f}" for x in hs["bootstrap_over_formal"]
                    )
                print(f"  {name:<12} {time.perf_counter() - t1:5.1f} s  {what}", flush=True)
                write_result(args.out, cells, models, stands, seeds, config, t_start, False)
    table = write_result(args.out, cells, models, stands, seeds, config, t_start, True)
    print_table(table)
    print(f"\nwrote {args.out} ({time.perf_counter() - t_start:.0f} s)")


def write_result(
    out: Path,
    cells: dict,
    models: list[str],
    stands: list[str],
    seeds: int,
    config: CalibrateConfig,
    t_start: float,
    complete: bool,
) -> dict:
    """Write the JSON result (after every cell, so that an interrupted run keeps its cells)."""
    table = {s: {m: summarise(rows) for m, rows in per.items()} for s, per in cells.items()}
    figures = {"cells": table, "worst": worst_cells(table), "paper": PAPER["delta_t_percent"]}
    figures["targets_met"] = targets_met(table)
    figures["raw"] = {s: dict(per) for s, per in cells.items()}
    figures["wall_s"] = time.perf_counter() - t_start
    figures["complete"] = complete
    setup = {
        "models": {m: [LASER_MODELS[m][0], LASER_MODELS[m][1].model_dump()] for m in models},
        "stands": stands,
        "seeds": seeds,
        "views": VIEWS,
        "scans": SCANS,
        "calibrate": config.model_dump(mode="json"),
    }
    results.write_result("bench_calibrate_matrix", figures, setup, out.parent)
    return table


def worst_cells(table: dict) -> dict[str, dict]:
    """Per stand and method, the laser model with the largest mean δ_t."""
    out: dict[str, dict] = {}
    for stand, per in table.items():
        for name, methods in per.items():
            for m, r in methods.items():
                if m.startswith("_"):
                    continue
                key = f"{stand}/{m}"
                if key not in out or r["delta_t_percent"] > out[key]["delta_t_percent"]:
                    out[key] = {"laser_model": name, **r}
    return out


def targets_met(table: dict) -> dict[str, bool]:
    """Issue 22's targets for joint on morozov2024, per laser-model cell."""
    out = {}
    for name, methods in table.get("morozov2024", {}).items():
        j = methods.get("joint")
        lo, hi = TARGETS["ratio_rms"]
        out[name] = bool(
            j is not None
            and j["delta_t_percent"] <= TARGETS["delta_t_percent"]
            and j["rotation_error_deg"] <= TARGETS["rotation_error_deg"]
            and lo <= j["ratio_rms"] <= hi
        )
    return out


def print_table(table: dict) -> None:
    head = f"{'stand':<12} {'laser model':<12} {'method':<7} {'runs':>4} {'δ_t %':>7} "
    head += f"{'max %':>7} {'paper %':>7} {'rot °':>7} {'err/σ':>6}"
    print("\n" + head + "\n" + "-" * len(head))
    for stand, per in table.items():
        for name, methods in per.items():
            for m, r in methods.items():
                if m.startswith("_"):
                    continue
                paper = PAPER_METHOD.get(m)
                ref = f"{paper:>7.2f}" if paper is not None else f"{'–':>7}"
                print(
                    f"{stand:<12} {name:<12} {m:<7} {r['runs']:>4d} {r['delta_t_percent']:>7.2f} "
                    f"{r['delta_t_max_percent']:>7.2f} {ref} {r['rotation_error_deg']:>7.3f} "
                    f"{r['ratio_rms']:>6.2f}"
                )
    for key, r in worst_cells(table).items():
        print(f"worst {key}: {r['laser_model']} δ_t {r['delta_t_percent']:.2f} %")


if __name__ == "__main__":
    main()

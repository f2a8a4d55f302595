"""Chessboard calibration of a mobile-robot rig: degenerate motion, 360° laser, bad pairs, clutter.

Sessions from ``datasets.simulate.rig_board`` (a 0.5 × 0.3 m board at
0.5–1.5 m, a 360° laser, a room with a box and a wall beside the board, two
mismatched image/scan pairs) go through the checkerboard method without a
mounting guess.  Per motion (``full``, ``yaw_only``, ``yaw_only_near``) and
range scale (1, 0.95), over seeds no test uses:

* the observable directions' errors (yaw, the horizontal position) — on
  ``yaw_only`` they must be as good as on ``full`` with the same views;
* the held directions (roll, pitch, height on ``yaw_only``): their distance
  from the prior's value and the σ reported for them (the prior's σ);
* honesty: the observable directions' error over their reported σ;
* mismatched pairs found, good views wrongly rejected, views whose chosen
  segment is not the board (distractor picks), the range scale's error;
* the worst case of every figure, not only the mean.

Run: ``.venv/bin/python -m hybridnav.benchmarks.bench_calibrate_rig [--quick]``;
writes ``benchmarks/results/bench_calibrate_rig.json``.
"""

from __future__ import annotations

import argparse
import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.benchmarks import results
from hybridnav.datasets.errors import CalibrationError
from hybridnav.datasets.simulate.rig_board import RigBoardOptions, RigSession, simulate_rig_board
from hybridnav.stages.calibrate.calibrate import calibrate_views
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.plate import target_observation
from hybridnav.stages.calibrate.posemath import local
from hybridnav.stages.calibrate.segmentation import AveragedScan, join_occluded, segment_scan
from hybridnav.stages.calibrate.views import RawView

RESULT = Path(__file__).resolve().parent / "results" / "bench_calibrate_rig.json"
SEEDS_QUICK = (101, 102, 103)
SEEDS_FULL = tuple(range(101, 111))


def raw_views(session: RigSession, config: CalibrateConfig) -> list[RawView]:
    """The session as the stage sees it after detection: targets and segmented scans."""
    out = []
    sigma_r = session.options.range_sigma or 0.005
    for i, v in enumerate(session.views):
        target = target_observation(
            session.stand.corners_O(), v.corners_px, session.K, np.zeros(len(v.corners_px))
        )
        n = len(v.scans)
        mean = np.nanmean(v.scans, axis=0) if n > 1 else v.scans[0]
        scan = AveragedScan(
            session.angles,
            mean,
            np.full(len(mean), sigma_r / math.sqrt(n)),
            n,
            session.angle_increment,
        )
        segments = tuple(
            join_occluded(scan, segment_scan(scan, config.laser_settings), config.laser_settings)
        )
        out.append(RawView(10**9 * (i + 1), i, n, target, None, scan, segments))
    return out


def run_session(options: RigBoardOptions, config: CalibrateConfig) -> dict[str, Any]:
    """One session through the checkerboard method; its figures against the truth."""
    session = simulate_rig_board(options)
    raw = raw_views(session, config)
    try:
        run = calibrate_views(raw, session.stand, session.K, None, config)
    except CalibrationError as exc:
        return {"failed": str(exc)}
    res = run.results["checkerboard"]
    err = local(session.T_C_L, res.T_C_L)  # laser axes: roll, pitch, yaw, x, y, z
    obs = res.observability or {}
    axes = obs.get("axes", [])
    bad = {i for i, v in enumerate(session.views) if v.mismatched}
    rejected = {i for i, v in enumerate(run.views) if not res.outcomes[v.t_ns].accepted}
    wrong = 0
    for i, v in enumerate(run.views):
        if res.outcomes[v.t_ns].accepted and v.laser is not None and i not in bad:
            truth = set(session.views[i].board_beams.tolist())
            seg = v.laser.segments["board"]
            idx = np.round((seg.angles - session.angles[0]) / session.angle_increment)
            wrong += int(len(truth & set(idx.astype(int).tolist())) < 0.5 * len(idx))
    return {
        "yaw_error_deg": math.degrees(abs(err[2])),
        "horizontal_error_mm": 1000.0 * math.hypot(err[3], err[4]),
        "height_error_mm": 1000.0 * abs(err[5]),
        "tilt_error_deg": math.degrees(math.hypot(err[0], err[1])),
        "yaw_error_over_sigma": abs(err[2]) / math.radians(axes[2]["sigma"]) if axes else None,
        "horizontal_error_over_sigma": max(
            abs(err[3]) / (axes[3]["sigma"] / 1000.0), abs(err[4]) / (axes[4]["sigma"] / 1000.0)
        )
        if axes
        else None,
        "held": [a["name"] for a in axes if a["source"] == "prior"],
        "sigma": {a["name"]: a["sigma"] for a in axes},
        "range_scale": obs.get("range_scale"),
        "range_scale_error": abs(obs.get("range_scale", 1.0) - 1.0 / options.range_scale),
        "range_scale_source": obs.get("range_scale_source"),
        "mismatched_found": len(bad & rejected),
        "mismatched": len(bad),
        "good_rejected": len(rejected - bad),
        "distractor_picks": wrong,
        "laser_rms_mm": 1000.0 * (res.laser_rms_m or math.nan),
    }


def _summary(rows: list[dict[str, Any]]) -> dict[str, Any]:
    ok = [r for r in rows if "failed" not in r]
    out: dict[str, Any] = {"sessions": len(rows), "failed": len(rows) - len(ok)}
    for key in (
        "yaw_error_deg",
        "horizontal_error_mm",
        "height_error_mm",
        "tilt_error_deg",
        "range_scale_error",
        "laser_rms_mm",
        "yaw_error_over_sigma",
        "horizontal_error_over_sigma",
    ):
        vals = np.array([r[key] for r in ok], dtype=float)
        if len(vals):
            out[key] = {"rms": float(np.sqrt(np.mean(vals**2))), "worst": float(vals.max())}
    for key in ("mismatched_found", "mismatched", "good_rejected", "distractor_picks"):
        out[key] = int(sum(r[key] for r in ok))
    held: dict[str, int] = {}
    for r in ok:
        for name in r["held"]:
            held[name] = held.get(name, 0) + 1
    out["held_directions"] = held
    return out


def benchmark(seeds: tuple[int, ...]) -> dict[str, Any]:
    """Every case over ``seeds``: per-case summaries and per-session rows."""
    config = CalibrateConfig(method="checkerboard", overlays=False)
    measured = config.model_copy(
        update={"priors": config.priors.model_copy(update={"laser_height_m": -0.047})}
    )  # a measured height 3 mm off the true −50 mm: held directions must equal it
    cases: dict[str, Any] = {}
    for motion in ("full", "yaw_only", "yaw_only_near"):
        for scale in (1.0, 0.95):
            for label, cfg in (("no height prior", config), ("measured height", measured)):
                if motion == "full" and label == "measured height":
                    continue
                name = f"{motion}, range scale {scale}, {label}"
                rows = [
                    run_session(
                        RigBoardOptions(motion=motion, range_scale=scale, mismatched=2, seed=s),
                        cfg,
                    )
                    for s in seeds
                ]
                cases[name] = {"summary": _summary(rows), "sessions": rows}
                print(name, json.dumps(cases[name]["summary"]))
    return cases


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="3 seeds instead of 10")
    args = parser.parse_args()
    seeds = SEEDS_QUICK if args.quick else SEEDS_FULL
    figures = benchmark(seeds)
    setup = {"seeds": seeds, "config": CalibrateConfig().model_dump(mode="json")}
    summary = {k: {"summary": v["summary"], "sessions": v["sessions"]} for k, v in figures.items()}
    results.write_result("bench_calibrate_rig", summary, setup, RESULT.parent)
    print(f"wrote {RESULT}")


if __name__ == "__main__":
    main()

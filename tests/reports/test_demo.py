"""``hybridnav demo`` end to end, run once per session (slow: about 3 minutes on 2 cores)."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
from hybridnav.datasets.native import open_native
from hybridnav.stages.contract import StageContext
from hybridnav.stages.map import STAGE as MAP
from hybridnav.stages.map import MapConfig

from .conftest import ARTIFACTS, DemoRun, chromium_check
from .test_evo_agreement import check_against_evo
from .test_rerun_recording import EXPECTED_NAVIGATION, check_recording

pytestmark = pytest.mark.slow

CPU_BUDGET_S = 2 * 180.0
"""3 minutes on 2 cores: the demo may use at most 360 CPU-seconds.  CPU time, unlike wall
time, does not grow when other jobs share the machine; the wall time on an idle machine
is what benchmarks/bench_demo.py measures."""

FIGURES = {
    "calibration method": ("calibration", ["calibration", "methods", 0, "method"]),
    "T_CL rotation error": (
        "calibration",
        ["calibration", "methods", 0, "errors", "rotation_error_deg"],
    ),
    "T_CL translation error": (
        "calibration",
        ["calibration", "methods", 0, "errors", "translation_error_mm"],
    ),
    "T_CL delta_t": ("calibration", ["calibration", "methods", 0, "errors", "delta_t_percent"]),
    "views accepted": ("calibration", ["calibration", "views", "accepted"]),
    "distance travelled": ("navigation", ["trajectory", "fused", "distance_m"]),
    "ATE fused (SE(3) aligned)": ("navigation", ["trajectory", "fused", "ate_se3", "rmse"]),
    "ATE IMU only (SE(3) aligned)": (
        "navigation",
        ["trajectory", "imu_only", "ate_se3", "rmse"],
    ),
    "final error fused": ("navigation", ["trajectory", "fused", "final_error_m"]),
    "NEES below 95% bound": ("navigation", ["trajectory", "nees", "fraction_inside_95"]),
    "map points": ("navigation", ["map", "points"]),
    "map mean distance to world": ("navigation", ["map", "distance_to_world", "mean_m"]),
    "map 95th pct distance": ("navigation", ["map", "distance_to_world", "p95_m"]),
    "map mean distance, aligned": (
        "navigation",
        ["map", "distance_to_world_aligned", "mean_m"],
    ),
}
"""Every row of the demo's table and where metrics.json holds it (independent of the CLI)."""


def metrics(run: DemoRun, kind: str) -> dict:
    return json.loads((run.out / f"demo-{kind}" / "metrics.json").read_text())


def lookup(data: object, path: list) -> object:
    for key in path:
        data = data[key]  # type: ignore[index]
    return data


def printed_rows(stdout: str) -> dict[str, str]:
    rows = {}
    for line in stdout.splitlines():
        cells = [c.strip() for c in re.split(r"[│┃]", line) if c.strip()]
        if len(cells) >= 2:
            rows[cells[0]] = cells[1]
    return rows


def test_demo_within_budget(demo_run: DemoRun) -> None:
    print(f"demo: wall {demo_run.wall_s:.1f} s, CPU {demo_run.cpu_s:.1f} s")
    assert demo_run.cpu_s <= CPU_BUDGET_S


def test_printed_figures_match_metrics_json(demo_run: DemoRun) -> None:
    rows = printed_rows(demo_run.stdout)
    for label, (kind, path) in FIGURES.items():
        value = lookup(metrics(demo_run, kind), path)
        assert label in rows, label
        if isinstance(value, str):
            assert rows[label] == value
        elif isinstance(value, int):
            assert int(rows[label]) == value, label
        else:
            assert float(rows[label]) == pytest.approx(value, rel=5e-4), label
    for name in ("demo-calibration", "demo-navigation"):
        for file in ("report.html", "recording.rrd"):
            assert str(demo_run.out / name / file) in demo_run.stdout


def test_demo_reports_open_in_chromium(demo_run: DemoRun) -> None:
    for name, sections in (("demo-navigation", 6), ("demo-calibration", 4)):
        result = chromium_check(
            demo_run.out / name / "report.html", screenshot=ARTIFACTS / f"report-{name}.png"
        )
        assert result["bad_images"] == [] and result["broken"] == [], name
        assert result["images"] >= 8 and result["sections"] >= sections, name


def test_demo_recordings(demo_run: DemoRun) -> None:
    check_recording(
        demo_run.out / "demo-navigation" / "recording.rrd",
        EXPECTED_NAVIGATION | {"/world/body/laser1", "/world/body/laser1/scan"},
    )
    check_recording(
        demo_run.out / "demo-calibration" / "recording.rrd",
        {
            "/world/body/cam0/image",
            "/world/body/cam0/image/laser",
            "/world/body/laser/scan",
            "/world/stand",
            "/world/stand/outline",
            "/world/stand_truth",
            "/world/stand_truth/outline",
        },
    )


def test_demo_metrics_agree_with_evo(demo_run: DemoRun, tmp_path: Path) -> None:
    check_against_evo(demo_run.out / "demo-navigation", tmp_path, ("fused",))


def test_one_figure_per_trajectory(demo_run: DemoRun) -> None:
    """metrics.json holds each trajectory's ATE and RPE once, equal to fuse_metrics.json's."""
    out = demo_run.out / "demo-navigation"
    metrics = json.loads((out / "metrics.json").read_text())
    fuse = json.loads((out / "fuse_metrics.json").read_text())
    assert "evaluation" not in metrics["fusion"]
    for name in ("fused", "imu_only", "nees", "imu_only_over_fused_ate"):
        assert metrics["trajectory"][name] == fuse["evaluation"][name], name


def test_demo_map_accuracy(demo_run: DemoRun, tmp_path: Path) -> None:
    """Along the true trajectory (with the demo's own calibration) the map lies within 1.5 σ
    of the surfaces; along the fused one its error is the navigation error plus that."""
    out = demo_run.out / "demo-navigation"
    nav = metrics(demo_run, "navigation")
    sigma = nav["map"]["range_sigma_m"]
    ctx = StageContext(
        dataset=open_native(demo_run.out / "datasets" / "demo-navigation"),
        out_dir=out,
        work_dir=tmp_path,
        config=MapConfig(trajectory_file="trajectory_gt.tum", color=False),
        calibration=demo_run.out / "demo-calibration" / "calibration.yaml",
    )
    MAP.run(ctx)
    along_truth = json.loads((tmp_path / "map_metrics.json").read_text())["distance_to_world"]
    assert along_truth["mean_m"] <= 1.5 * sigma
    fused = nav["map"]["distance_to_world"]["mean_m"]
    unaligned = nav["trajectory"]["fused"]["ate_unaligned"]["rmse"]
    assert fused <= unaligned + 1.5 * sigma
    assert nav["map"]["colored_fraction"] > 0.3
    # The vertical laser's ground factors hold the height: without them the demo map was
    # 161 mm (16 σ) from the surfaces. With them, the matches to older scans, the camera
    # weighted at 7 px and the facade factors it is 10.7 mm, the same to the bit with one
    # or two threads (10.1-14.9 mm under six solver settings that should not matter,
    # before the facades: README, "camera bearings weighted at 7 px"). This bound is the
    # issue's (1.5 σ on the demo session); it is not a bound on the method: the same
    # scenario on other seeds gives 12.6-89.1 mm, median 16.0 mm, the drift of a pitch
    # and a heading nothing observes on a straight drive (README, "The demo's scenario
    # on other draws"). Aligned to the truth (the drift taken out) it is 7.1 mm: 1.5 σ
    # guards the map's shape.
    assert nav["fusion"]["factors"]["ground"] > 100
    # Both lasers see the facades of the demo's streets at most keyframes (198 factors
    # over 120 keyframes): the roll is measured.
    assert nav["fusion"]["factors"]["facade"] > 100
    # The prediction gate refuses along-street ICP misses of the long street (three in the
    # demo's run; fused with the true T_CL the one refused was 123 mm off the truth where
    # the IMU predicted to 10 mm), and no more than a few: the other matches agree.
    reasons = json.loads((out / "fuse_metrics.json").read_text())["skip_reasons"]
    gated = reasons.get("scan_matching: ICP correction inconsistent with the IMU prediction", 0)
    assert 1 <= gated <= 5
    assert fused <= 1.5 * sigma
    assert nav["map"]["distance_to_world_aligned"]["mean_m"] <= 1.5 * sigma


def test_report_rebuild(demo_run: DemoRun) -> None:
    """``hybridnav report OUT`` rebuilds through the runner from the stage outputs: the same
    figures, and a report manifest keyed as ``hybridnav run`` keys it."""
    import subprocess
    import sys

    from hybridnav.pipeline.workspace import read_manifest

    out = demo_run.out / "demo-navigation"
    before = json.loads((out / "metrics.json").read_text())
    key = read_manifest(out, "report").key
    exe = Path(sys.executable).parent / "hybridnav"
    done = subprocess.run(
        [str(exe), "report", str(demo_run.out)],
        capture_output=True,
        text=True,
        timeout=300,
        check=False,
    )
    assert done.returncode == 0, done.stderr[-2000:]
    after = json.loads((out / "metrics.json").read_text())
    for key_ in ("trajectory", "map", "calibration", "fusion", "inspect"):
        assert after[key_] == before[key_], key_
    assert read_manifest(out, "report").key == key

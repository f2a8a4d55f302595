"""The report stage on hand-made stage outputs: contents, metrics.json, determinism."""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import replace

import numpy as np
import pandas as pd
import pytest
from hybridnav.datasets.geometry import rotation_angle_deg
from hybridnav.reports.html import is_self_contained

from .conftest import EARLIER, T_C_L_EST, T_C_L_TRUE, Run, build_report


def test_every_section_is_in_both_renderings(handmade: Run) -> None:
    html = (handmade.out_dir / "report.html").read_text()
    md = (handmade.out_dir / "report.md").read_text()
    for section in ("health", "calibration", "trajectory", "map", "cost", "notes"):
        assert f'<section id="{section}">' in html
        assert f'<a id="{section}"></a>' in md
    assert is_self_contained(html)
    figures = re.findall(r"!\[[^\]]*\]\((figures/[^)]+)\)", md)
    assert len(figures) == html.count("<img ") >= 10
    for rel in figures:
        assert (handmade.out_dir / rel).stat().st_size > 100, rel
    for name in (
        "trajectory_top",
        "error_envelope",
        "rpe",
        "rotation_error",
        "nees",
        "map_top",
        "map_distances",
        "calibration_views",
        "calibration_residuals_px",  # target fit and hoang: pixels
        "calibration_residuals_whitened",  # joint: whitened, never on the pixel axis
        "cost",
        "sensor_rates",
    ):
        assert f"figures/{name}.png" in figures, name
    assert "figures/overlay_0.jpg" in figures


def test_metrics_json_gathers_the_stage_outputs(handmade: Run) -> None:
    m = json.loads((handmade.out_dir / "metrics.json").read_text())
    out = handmade.out_dir
    assert m["inspect"] == json.loads((out / "inspect.json").read_text())
    assert m["map"] == json.loads((out / "map_metrics.json").read_text())
    assert m["fusion"] == json.loads((out / "fuse_metrics.json").read_text())
    assert "cost" not in m  # timings only in cost.csv: metrics.json is reproducible
    cost = pd.read_csv(out / "cost.csv").set_index("stage")
    assert cost.loc["fuse", "wall_s"] == 3.0
    assert cost.loc["fuse", "time_over_real_time"] == pytest.approx(1.5)
    assert m["notes"]["map"] == ["map note"]
    assert m["dataset"]["calibration"] == str(handmade.calibration.resolve())


def test_report_text_and_metrics_are_reproducible(handmade: Run, tmp_path) -> None:
    """Another run's timings change cost.csv only, never report.md or metrics.json."""
    copy = Run(tmp_path / "ds", tmp_path / "out", handmade.calibration)
    shutil.copytree(handmade.root, copy.root)
    shutil.copytree(handmade.out_dir, copy.out_dir)
    slower = tuple(replace(r, wall_s=10 * r.wall_s, cpu_s=7 * r.cpu_s) for r in EARLIER)
    build_report(copy, earlier=slower)
    assert (copy.out_dir / "report.md").read_text() == (handmade.out_dir / "report.md").read_text()
    a, b = (json.loads((r.out_dir / "metrics.json").read_text()) for r in (handmade, copy))
    a["dataset"].pop("root"), b["dataset"].pop("root")
    assert a == b
    assert (copy.out_dir / "cost.csv").read_bytes() != (handmade.out_dir / "cost.csv").read_bytes()


def test_calibration_errors_against_the_truth(handmade: Run) -> None:
    cal = json.loads((handmade.out_dir / "metrics.json").read_text())["calibration"]
    joint, hoang = cal["methods"]
    assert joint["method"] == "joint" and joint["chosen"] and hoang["method"] == "hoang"
    dt = np.linalg.norm(T_C_L_EST[:3, 3] - T_C_L_TRUE[:3, 3])
    assert joint["errors"]["translation_error_mm"] == pytest.approx(1000 * dt)
    assert joint["errors"]["delta_t_percent"] == pytest.approx(
        100 * dt / np.linalg.norm(T_C_L_TRUE[:3, 3])
    )
    assert joint["errors"]["rotation_error_deg"] == pytest.approx(
        rotation_angle_deg(T_C_L_EST[:3, :3], T_C_L_TRUE[:3, :3])
    )
    assert joint["sigma"]["translation_mm"][1] == pytest.approx(1000 * np.sqrt(2.5e-4))
    # σ_y = 15.8 mm exceeds the 10 mm threshold: an observability warning names that axis.
    assert len(joint["warnings"]) == 1 and "y +1.00" in joint["warnings"][0]
    assert cal["views"] == {
        "total": 6,
        "accepted": 4,
        "rejected": 2,
        "reasons": {"ring out of image": 2},
    }
    html = (handmade.out_dir / "report.html").read_text()
    assert "weakly observed" in html and "joint (chosen)" in html
    assert "hoang: p4 guessed" in html
    # Paper Table 1's columns: the calibrate stage's mean signed feature-point errors.
    row = re.search(r"<tr><td>hoang</td><td>4</td><td>([^<]*)</td><td>([^<]*)</td>", html)
    assert row is not None and row.groups() == ("-0.062", "-0.086")


def test_nees_of_a_consistent_estimate(handmade: Run) -> None:
    """Position noise σ = 5 cm with a declared σ = 5 cm: position NEES averages 3."""
    cons = json.loads((handmade.out_dir / "metrics.json").read_text())["trajectory"]["nees"]
    assert 2.0 < cons["position_mean"] < 4.2
    assert cons["position_fraction_inside_95"] > 0.85
    assert cons["bound_95"] == pytest.approx(12.5916, rel=1e-4)


def test_rebuild_gives_identical_files(handmade: Run, tmp_path) -> None:
    copy = Run(tmp_path / "ds", tmp_path / "out", handmade.calibration)
    shutil.copytree(handmade.root, copy.root)
    shutil.copytree(handmade.out_dir, copy.out_dir)
    build_report(copy)
    for name in ("report.md", "nees.csv", "figures/nees.png", "figures/map_top.png"):
        assert (handmade.out_dir / name).read_bytes() == (copy.out_dir / name).read_bytes(), name
    a, b = (json.loads((r.out_dir / "metrics.json").read_text()) for r in (handmade, copy))
    assert a["dataset"].pop("root") != b["dataset"].pop("root")
    assert a == b

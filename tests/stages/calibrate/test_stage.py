"""The calibrate stage end to end: ``hybridnav calibrate`` on simulated sessions, its files."""

from __future__ import annotations

import csv
import json
import os
import re
import subprocess
import sys
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from hybridnav.datasets.geometry import is_rigid
from hybridnav.datasets.groundtruth import read_stand_poses
from hybridnav.stages.calibrate import STAGE, CalibrateConfig
from hybridnav.stages.calibrate.outputs import VIEW_COLUMNS
from hybridnav.stages.contract import StageContext

SPEC_KEYS = {"T_CL", "covariance", "method", "stand", "views", "residuals"}


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "400"}  # rich tables unwrapped, messages on one line
    return subprocess.run(
        [sys.executable, "-m", "hybridnav.pipeline.cli", *args],
        capture_output=True, text=True, timeout=600, env=env,
    )  # fmt: skip


@pytest.fixture(scope="module")
def cli_out(morozov_session, tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("calout")
    proc = _cli("calibrate", str(morozov_session.path), "--out", str(out), "--method", "all")
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out / morozov_session.path.name


def test_outputs_per_spec(cli_out: Path, morozov_session) -> None:
    doc = yaml.safe_load((cli_out / "calibration.yaml").read_text())
    assert set(doc) >= SPEC_KEYS
    assert doc["method"] == "joint"
    T = np.array(doc["T_CL"]["data"]).reshape(4, 4)
    cov = np.array(doc["covariance"]["data"]).reshape(6, 6)
    assert is_rigid(T, 1e-9)
    assert np.allclose(cov, cov.T) and np.all(np.linalg.eigvalsh(cov) > 0)
    assert doc["views"]["total"] == 10 and doc["views"]["used"] + doc["views"]["rejected"] == 10
    assert doc["stand"]["type"] == "morozov2024"
    for method in ("paper", "hoang", "joint"):
        assert (
            yaml.safe_load((cli_out / f"calibration_{method}.yaml").read_text())["method"] == method
        )
    overlays = sorted((cli_out / "overlays").glob("*.png"))
    assert len(overlays) == 10
    assert cv2.imread(str(overlays[0])).shape == (384, 512, 3)  # overlay_scale 0.5


def test_views_csv(cli_out: Path, morozov_session) -> None:
    rows = list(csv.reader((cli_out / "calibration_views.csv").open()))
    header, body = rows[0], rows[1:]
    assert tuple(header[: len(VIEW_COLUMNS)]) == VIEW_COLUMNS
    assert {"accepted_paper", "accepted_hoang", "accepted_joint"} <= set(header)
    assert len(body) == 10
    kinds = {v.t_ns: v.kind for v in morozov_session.clean.views}
    for row in body:
        accepted, reason = row[1] == "1", row[2]
        assert accepted == (reason == "")
        if kinds[int(row[0])] != "valid":
            assert not accepted and reason


def test_measured_stand_poses_match_the_truth(cli_out: Path, morozov_session) -> None:
    """``calibration_stand_poses.csv`` holds the camera's own measurement of every view
    whose rings were found; on the simulated session it must agree with the truth to well
    under what the recording shows (1°, 2 cm at 1.2–3 m) and miss only views without rings."""
    measured = read_stand_poses(cli_out / "calibration_stand_poses.csv")
    truth = read_stand_poses(morozov_session.path / "groundtruth" / "stand_poses.csv")
    true_by_t = dict(zip(truth.t_ns.tolist(), truth.T_C_O, strict=True))
    assert 6 <= len(measured.t_ns) <= 10
    views = list(csv.reader((cli_out / "calibration_views.csv").open()))[1:]
    with_target = {int(r[0]) for r in views if r[4] not in ("", "0")}
    assert set(measured.t_ns.tolist()) == with_target
    for t, T in zip(measured.t_ns.tolist(), measured.T_C_O, strict=True):
        D = np.linalg.solve(true_by_t[t], T)
        angle = np.degrees(np.arccos(np.clip((np.trace(D[:3, :3]) - 1) / 2, -1, 1)))
        assert angle < 1.0 and np.linalg.norm(D[:3, 3]) < 0.02, t


def test_no_nan_in_any_output(cli_out: Path) -> None:
    for path in cli_out.rglob("*"):
        if path.suffix in (".yaml", ".csv", ".json"):
            text = path.read_text()
            assert not re.search(r"\b(nan|NaN|inf|Infinity)\b", text), path


def test_metrics_against_truth(cli_out: Path) -> None:
    m = json.loads((cli_out / "calibrate_metrics.json").read_text())
    assert m["has_truth"] and m["chosen"] == "joint"
    joint = m["methods"]["joint"]
    assert joint["rotation_error_deg"] < 0.3
    assert joint["delta_t_percent"] < 3.0
    for method in ("paper", "hoang", "joint"):
        fig = m["methods"][method]
        assert fig["dp23_mean_m"] is not None and abs(fig["dp23_mean_m"]) < 0.02
        assert 0.5 < fig["detected_share"] <= 1.0
    assert m["views"]["rejected"] == 4


def test_outputs_are_deterministic(morozov_session, tmp_path: Path) -> None:
    """Same inputs, same bytes (cache keys rely on it)."""
    texts = []
    for k in range(2):
        out = tmp_path / f"run{k}"
        out.mkdir()
        ds = morozov_session.open()
        ctx = StageContext(
            dataset=ds, out_dir=out, work_dir=out, config=CalibrateConfig(overlays=False)
        )
        STAGE.run(ctx)
        texts.append(
            [(out / n).read_bytes() for n in ("calibration.yaml", "calibration_views.csv")]
        )
    assert texts[0] == texts[1]


def test_method_not_applicable_fails_clearly(morozov_session, tmp_path: Path) -> None:
    proc = _cli(
        "calibrate", str(morozov_session.path), "--out", str(tmp_path), "--method", "checkerboard"
    )
    assert proc.returncode != 0
    assert "does not apply to a morozov2024 stand" in proc.stdout + proc.stderr


def test_hoang_and_board_sessions_calibrate(hoang_session, board_session, tmp_path: Path) -> None:
    for session, methods in (
        (hoang_session, ("hoang", "joint")),
        (board_session, ("checkerboard", "joint")),
    ):
        out = tmp_path / session.path.name
        out.mkdir()
        ds = session.open()
        STAGE.run(
            StageContext(
                dataset=ds, out_dir=out, work_dir=out, config=CalibrateConfig(overlays=False)
            )
        )
        m = json.loads((out / "calibrate_metrics.json").read_text())
        assert set(m["methods"]) == set(methods), m["failures"]
        joint = m["methods"]["joint"]
        # Six valid views of a single plate: weak, and the covariance must say how weak.
        assert joint["rotation_error_deg"] < 1.0 and joint["delta_t_percent"] < 10.0
        assert max(abs(e) for e in joint["error_over_sigma"]) < 4.0

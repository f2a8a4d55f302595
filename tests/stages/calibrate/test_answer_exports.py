"""``hybridnav calibrate`` shows T_CL and exports it: the printed table, the report's
table and every export (Kalibr, URDF, tf2, JSON) read back equal the estimate."""

from __future__ import annotations

import json
import os
import shlex
import subprocess
import sys
from pathlib import Path

import gtsam
import numpy as np
import pytest
import yaml
from hybridnav.datasets.camchain import load_camchain
from hybridnav.datasets.geometry import make_T
from hybridnav.datasets.pose_readout import pose_readout
from hybridnav.datasets.urdf import load_urdf
from hybridnav.datasets.yamlio import dump_yaml
from scipy.spatial.transform import Rotation


def _cli(*args: str) -> subprocess.CompletedProcess:
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run(
        [sys.executable, "-m", "hybridnav.pipeline.cli", *args],
        capture_output=True, text=True, timeout=900, env=env,
    )  # fmt: skip


@pytest.fixture(scope="module")
def calibrated(board_session, tmp_path_factory) -> tuple[Path, str]:
    out = tmp_path_factory.mktemp("answer")
    proc = _cli("calibrate", str(board_session.path), "--out", str(out))
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out / board_session.path.name, proc.stdout


def _estimate(folder: Path, name: str = "calibration.yaml") -> tuple[np.ndarray, np.ndarray]:
    doc = yaml.safe_load((folder / name).read_text(encoding="utf-8"))
    T = np.array(doc["T_CL"]["data"], dtype=float).reshape(4, 4)
    return T, np.array(doc["covariance"]["data"], dtype=float).reshape(6, 6)


def _expected_cells(T: np.ndarray) -> list[str]:
    """Translation (mm, 1 decimal) and roll/pitch/yaw (deg, 3 decimals) computed here by
    another route: intrinsic Z-Y'-X'' angles are the fixed-axis x-y-z ones reversed."""
    yaw, pitch, roll = Rotation.from_matrix(T[:3, :3]).as_euler("ZYX", degrees=True)
    return [f"{1000 * v:.1f} ± " for v in T[:3, 3]] + [f"{a:.3f} ± " for a in (roll, pitch, yaw)]


def test_printed_table_contains_the_estimate(calibrated) -> None:
    folder, stdout = calibrated
    doc = yaml.safe_load((folder / "calibration.yaml").read_text(encoding="utf-8"))
    assert f"calibration.yaml = {doc['method']}" in stdout
    for name in ["calibration.yaml", *(p.name for p in folder.glob("calibration_*.yaml"))]:
        T, _ = _estimate(folder, name)
        for cell in _expected_cells(T):
            assert cell in stdout, (name, cell)
    used = f"{doc['views']['used']}/{doc['views']['total']}"
    assert used in stdout
    assert f"{doc['residuals']['laser_rms_m'] * 1000:.2f}" in stdout
    assert f"outputs in {folder}" in stdout


def test_report_is_written_and_opens_with_the_same_table(calibrated) -> None:
    folder, _ = calibrated
    assert (folder / "report.html").is_file()
    md = (folder / "report.md").read_text(encoding="utf-8")
    section = md[md.index("## Calibration") :]
    first_table = section[section.index("| T_CL |") :].split("\n\n")[0]
    T, _ = _estimate(folder)
    for cell in _expected_cells(T):
        assert cell in first_table, cell
    assert section.index("| T_CL |") < section.index("| method |")


def test_kalibr_export_round_trips_through_the_camchain_reader(calibrated, board_session):
    folder, _ = calibrated
    T, _ = _estimate(folder)
    cam = load_camchain(folder / "calibration.kalibr.yaml")["cam0"]
    assert cam.T_C_L is not None
    np.testing.assert_allclose(cam.T_C_L, T, rtol=0, atol=1e-12)
    camera = board_session.open().cameras["cam0"]
    assert tuple(cam.fields["intrinsics"]) == tuple(camera.intrinsics)
    assert tuple(cam.fields["resolution"]) == tuple(camera.resolution)
    assert cam.fields["distortion_model"] == camera.distortion_model
    assert tuple(cam.fields["distortion_coefficients"]) == tuple(camera.distortion_coefficients)
    raw = yaml.safe_load((folder / "calibration.kalibr.yaml").read_text(encoding="utf-8"))
    assert np.array(raw["cam0"]["T_cam_laser"]).shape == (4, 4)  # nested lists, Kalibr style


def test_urdf_export_round_trips_through_the_urdf_reader(calibrated) -> None:
    folder, _ = calibrated
    T, _ = _estimate(folder)
    tree = load_urdf(folder / "calibration.urdf")
    np.testing.assert_allclose(tree.T("cam0", "scan0"), T, rtol=0, atol=1e-12)
    assert tree.joints["scan0"].type == "fixed"


def test_tf2_lines_round_trip(calibrated) -> None:
    folder, _ = calibrated
    T, _ = _estimate(folder)
    lines = [
        ln for ln in (folder / "calibration.tf2.txt").read_text().splitlines() if ln[:1] != "#"
    ]
    ros2, ros1 = (shlex.split(ln) for ln in lines)
    named = dict(zip(ros2[4::2], ros2[5::2], strict=True))
    assert named["--frame-id"] == "cam0" and named["--child-frame-id"] == "scan0"
    rpy = [float(named[f"--{k}"]) for k in ("roll", "pitch", "yaw")]
    t = [float(named[f"--{k}"]) for k in ("x", "y", "z")]
    T2 = make_T(Rotation.from_euler("xyz", rpy).as_matrix(), t)
    np.testing.assert_allclose(T2, T, rtol=0, atol=1e-12)
    values = [float(v) for v in ros1[3:10]]
    T1 = make_T(Rotation.from_quat(values[3:]).as_matrix(), values[:3])
    np.testing.assert_allclose(T1, T, rtol=0, atol=1e-12)
    assert ros1[10:] == ["cam0", "scan0"]


def test_json_export_holds_the_estimate(calibrated) -> None:
    folder, _ = calibrated
    T, cov = _estimate(folder)
    doc = json.loads((folder / "calibration.json").read_text(encoding="utf-8"))
    np.testing.assert_array_equal(np.array(doc["T_CL"]), T)
    np.testing.assert_array_equal(np.array(doc["covariance"]), cov)
    assert doc["frames"] == {"parent": "cam0", "child": "scan0"}


def test_yaml_is_written_as_utf8(tmp_path: Path) -> None:
    dump_yaml(tmp_path / "x.yaml", {"warning": "σ = 0.3 deg along 0.86·x"})
    raw = (tmp_path / "x.yaml").read_bytes()
    assert "σ = 0.3 deg along 0.86·x".encode() in raw and b"\\x" not in raw


def test_readout_sigma_agrees_with_sampling_the_covariance() -> None:
    """σ of (t, rpy) from the Jacobian against the spread of GTSAM retractions T·Exp(ξ),
    ξ ~ N(0, Σ), on a pose with a correlated covariance (and a negative control)."""
    rng = np.random.default_rng(7)
    T = make_T(Rotation.from_euler("xyz", [0.4, -1.1, 2.5]).as_matrix(), [0.1, -0.05, 0.2])
    A = rng.normal(size=(6, 6)) * np.array([0.004] * 3 + [0.003] * 3)
    cov = A @ A.T
    r = pose_readout(T, cov)
    pose = gtsam.Pose3(T)
    samples = []
    for xi in rng.multivariate_normal(np.zeros(6), cov, size=20000):
        P = pose.retract(xi).matrix()
        yaw, pitch, roll = Rotation.from_matrix(P[:3, :3]).as_euler("ZYX", degrees=True)
        samples.append([*(1000 * P[:3, 3]), roll, pitch, yaw])
    spread = np.std(np.array(samples), axis=0)
    predicted = np.array([*r.sigma_translation_mm, *r.sigma_rpy_deg])
    np.testing.assert_allclose(predicted, spread, rtol=0.03)
    wrong = pose_readout(T, np.diag(np.diag(cov)))  # correlations dropped: must disagree
    assert not np.allclose(
        np.array([*wrong.sigma_translation_mm, *wrong.sigma_rpy_deg]), spread, rtol=0.03
    )

"""inspect_dataset on generated data: figures that can be checked against what was written."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest
from hybridnav.datasets.inspect import InspectReport, inspect_dataset
from hybridnav.datasets.open import open_dataset
from hybridnav.pipeline.cli import main


def _sensor(report: InspectReport, name: str):
    return next(s for s in report.sensors if s.name == name)


def test_figures_of_the_sample(native_template: tuple[Path, dict]) -> None:
    root, data = native_template
    report = inspect_dataset(open_dataset(root))
    assert report.dataset == "sample" and report.kind == "navigation"
    assert report.ground_truth == ["states", "T_C_L"]
    imu = _sensor(report, "imu0")
    assert imu.records == 200 and imu.skipped == 0 and imu.gaps == 0
    assert imu.rate_hz == pytest.approx(200.0) and imu.median_period_s == pytest.approx(0.005)
    assert imu.t_first_ns == int(data["t_imu"][0]) and imu.t_last_ns == int(data["t_imu"][-1])
    expected = np.linalg.norm(data["accel"], axis=1).mean()
    assert imu.accel_norm_mean_m_s2 == pytest.approx(expected)
    scan = _sensor(report, "scan0")
    r = data["ranges"]
    assert scan.no_return_beams == int(np.isnan(r).sum()) and scan.beams_total == r.size
    assert scan.range_min_m == pytest.approx(float(np.nanmin(r)))
    assert scan.range_mean_m == pytest.approx(float(np.nanmean(r)), rel=1e-6)
    cam = _sensor(report, "cam0")
    assert cam.image_size == (64, 48) and cam.image_type == "uint8 grey"
    assert cam.images_decoded == 10
    assert report.problems == []
    assert report.duration_s == pytest.approx((data["t_imu"][-1] - data["t_imu"][0]) * 1e-9)
    json.loads(report.to_json())


def test_gap_rate_and_size_problems(native_copy: Path) -> None:
    csv = native_copy / "imu0" / "data.csv"
    lines = csv.read_text().splitlines(keepends=True)
    del lines[100:150]  # a 0.25 s hole at 200 Hz
    csv.write_text("".join(lines))
    yaml_path = native_copy / "cam0" / "sensor.yaml"
    yaml_path.write_text(yaml_path.read_text().replace("[64, 48]", "[640, 48]"))
    report = inspect_dataset(open_dataset(native_copy))
    imu = _sensor(report, "imu0")
    assert imu.gaps == 1 and imu.largest_gap_s == pytest.approx(0.255)
    texts = [str(p) for p in report.problems]
    assert any("1 gap(s) longer than 5 median periods; the largest is 0.255 s" in t for t in texts)
    assert any("image is 64x48, sensor config says 640x48" in t for t in texts)


def test_calibration_session_and_rate_warning(calibration_template: Path, native_copy) -> None:
    """A stand session takes a few frames per view: its measured rate differs from the
    device's rate_hz by design and gets no warning; a navigation stream's does."""
    report = inspect_dataset(open_dataset(calibration_template))
    assert report.stand == "morozov2024"
    cam = _sensor(report, "cam0")
    assert abs(cam.rate_hz / cam.nominal_rate_hz - 1) > 0.5
    assert not [p for p in report.problems if "measured rate" in p.problem]
    yaml_path = native_copy / "imu0" / "sensor.yaml"
    text = yaml_path.read_text()
    assert "rate_hz: 200" in text
    yaml_path.write_text(text.replace("rate_hz: 200", "rate_hz: 400"))
    report = inspect_dataset(open_dataset(native_copy))
    assert any("measured rate" in p.problem for p in report.problems if p.sensor == "imu0")


def test_session_problems(native_copy: Path) -> None:
    shutil.rmtree(native_copy / "imu0")
    csv = native_copy / "scan0" / "data.csv"
    csv.write_text(csv.read_text().splitlines(keepends=True)[0])
    report = inspect_dataset(open_dataset(native_copy))
    texts = [p.problem for p in report.problems]
    assert "navigation session without an IMU" in texts
    assert "no records" in texts


def test_no_decode_leaves_images_alone(native_template: tuple[Path, dict]) -> None:
    report = inspect_dataset(open_dataset(native_template[0]), decode_images=False)
    cam = _sensor(report, "cam0")
    assert cam.records == 10 and cam.images_decoded == 0 and cam.image_size is None


def test_cli_prints_tables_and_writes_json(
    native_template: tuple[Path, dict], tmp_path: Path, capsys
) -> None:
    out = tmp_path / "inspect.json"
    assert main(["inspect", str(native_template[0]), "--json", str(out)]) == 0
    printed = capsys.readouterr().out
    for needle in ("sensors", "ranges", "images", "imu0", "scan0", "cam0", "no problems found"):
        assert needle in printed
    report = InspectReport.model_validate_json(out.read_text())
    assert _sensor(report, "scan0").records == 40

"""report.html in a real headless Chromium: every figure loads, no link is broken."""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import ARTIFACTS, Run, chromium_check


def test_report_opens_in_chromium(handmade: Run) -> None:
    report = handmade.out_dir / "report.html"
    shot = ARTIFACTS / "report-handmade.png"
    result = chromium_check(report, screenshot=shot)
    assert result["images"] == report.read_text().count("<img ") >= 10
    assert result["bad_images"] == []
    assert result["broken"] == []
    assert result["links"] >= 6 + 4  # the table of contents and the files beside
    assert result["sections"] == 6
    assert shot.stat().st_size > 20_000


def test_the_check_finds_broken_figures_and_links(handmade: Run, tmp_path) -> None:
    """Negative control: a figure that does not decode and a link to nothing are caught."""
    folder = tmp_path / "broken"
    shutil.copytree(handmade.out_dir, folder, ignore=shutil.ignore_patterns("figures"))
    text = (folder / "report.html").read_text()
    text = text.replace('src="data:image/png;base64,iVBOR', 'src="data:image/png;base64,AAAA', 1)
    text = text.replace('href="nees.csv"', 'href="missing.csv"').replace('href="#map"', 'href="#x"')
    (folder / "report.html").write_text(text)
    result = chromium_check(folder / "report.html")
    assert len(result["bad_images"]) == 1
    assert sorted(result["broken"]) == ["#x", "missing.csv"]


REAL = Path(
    os.environ.get(
        "HYBRIDNAV_REAL_DATA",
        Path(__file__).resolve().parents[2] / ".." / "shared" / "data" / "real",
    )
)


@pytest.fixture(scope="module")
def hokuyo_report(tmp_path_factory) -> Path:
    """``hybridnav calibrate`` (with its report) on the real hokuyo-chessboard session."""
    session = REAL / "hokuyo-chessboard"
    if not session.is_dir():
        pytest.skip(f"real recordings not found at {REAL} (set HYBRIDNAV_REAL_DATA)")
    out = tmp_path_factory.mktemp("hokuyo")
    command = [sys.executable, "-m", "hybridnav.pipeline.cli", "calibrate", str(session)]
    proc = subprocess.run(
        [*command, "--out", str(out)], capture_output=True, text=True, timeout=1200
    )
    assert proc.returncode == 0, proc.stdout + proc.stderr
    return out / "hokuyo-chessboard" / "report.html"


def test_real_chessboard_report_shows_accepted_views_first_and_each_warning_once(
    hokuyo_report: Path,
) -> None:
    html = hokuyo_report.read_text(encoding="utf-8")
    captions = re.findall(r"view \d+ at [\d.]+ s \(([^)]*)\): laser points", html)
    views = (hokuyo_report.parent / "calibration_views.csv").read_text().splitlines()[1:]
    accepted = sum(row.split(",")[1] == "1" for row in views)
    assert 0 < accepted < len(views) and captions
    shown = min(len(captions), accepted)
    assert all(c == "accepted" for c in captions[:shown])  # accepted views first
    warnings = re.findall(r'<p class="warning">(.*?)</p>', html)
    assert warnings and len(warnings) == len(set(warnings))  # each warning once
    assert "measured rate" not in html  # a stand session's rate is not the device's
    assert html.index("<th>T_CL</th>") < html.index("<th>method</th>")  # the answer first
    md = hokuyo_report.with_suffix(".md").read_text(encoding="utf-8")
    assert "figures/calibration_views.png" not in md  # a chessboard has no p2..p4 to draw
    assert "figures/calibration_residuals_px.png" in md  # one unit per residual plot
    assert "figures/calibration_residuals_m.png" in md


def test_real_chessboard_report_opens_in_chromium(hokuyo_report: Path) -> None:
    shot = ARTIFACTS / "report-hokuyo-chessboard.png"
    result = chromium_check(hokuyo_report, screenshot=shot)
    assert result["bad_images"] == [] and result["broken"] == []
    assert shot.stat().st_size > 20_000

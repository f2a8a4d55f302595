"""CLI rough edges of issue 24 that need no real run."""

from __future__ import annotations

import resource
import subprocess
import sys
from pathlib import Path


def _cli(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "hybridnav.pipeline.cli", *args],
        capture_output=True, text=True, timeout=300,
    )  # fmt: skip


def test_calibration_without_T_CL_fails_before_any_stage(tmp_path: Path) -> None:
    bad = tmp_path / "calibration.yaml"
    bad.write_text("method: joint\nviews: {used: 3}\n", encoding="utf-8")
    out = tmp_path / "out"
    (tmp_path / "ds").mkdir()
    proc = _cli("run", str(tmp_path / "ds"), "--out", str(out), "--calibration", str(bad))
    assert proc.returncode == 2
    expected = f"error: {bad}: key 'T_CL': --calibration: required key is missing"
    assert proc.stderr.strip() == expected
    assert not out.exists()


def test_bad_trajectory_format_is_one_line(tmp_path: Path) -> None:
    proc = _cli("run", str(tmp_path), "--out", str(tmp_path / "o"), "--trajectory-format", "ply")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
    assert "--trajectory-format" in proc.stderr and "'ply'" in proc.stderr


def test_missing_dataset_is_said_before_the_stages_load(tmp_path: Path) -> None:
    """``run /nonexistent`` used to import every stage (gtsam, open3d: ~10 s of CPU on this
    machine) before saying so; now it costs the CLI's start-up only."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime
    proc = _cli("run", str(tmp_path / "nonexistent"), "--out", str(tmp_path / "out"))
    cpu_s = resource.getrusage(resource.RUSAGE_CHILDREN).ru_utime - before
    assert proc.returncode == 2
    assert proc.stderr.strip() == f"error: {tmp_path / 'nonexistent'}: dataset not found"
    assert cpu_s < 3.0, cpu_s
    assert not (tmp_path / "out").exists()

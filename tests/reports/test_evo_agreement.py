"""The report's trajectory figures agree with evo's command-line tools on the same TUM files."""

from __future__ import annotations

import json
import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from .conftest import Run


def evo(tool: str, *args: str, cwd: Path) -> dict[str, float]:
    """Run ``evo_ape``/``evo_rpe`` and parse the statistics it prints."""
    exe = shutil.which(tool) or str(Path(sys.executable).parent / tool)
    env = {**os.environ, "HOME": str(cwd), "MPLBACKEND": "Agg"}
    out = subprocess.run(
        [exe, "tum", *args, "--no_warnings"],
        capture_output=True,
        text=True,
        cwd=cwd,
        env=env,
        timeout=120,
        check=True,
    ).stdout
    return {
        k: float(v) for k, v in re.findall(r"^\s*(rmse|mean|max|median)\s+([-\d.e+]+)$", out, re.M)
    }


INTERPOLATE = ("--sync_method", "interpolation")
"""Our association: the truth interpolated at each estimate's time (stages.fuse.metrics)."""


def check_against_evo(
    out_dir: Path, tmp: Path, estimates: tuple[str, ...] = ("fused", "imu_only")
) -> None:
    """Shared with the demo test: ATE aligned and not, RPE at every reported segment.

    The unaligned ATE is compared only where the estimate shares the truth's frame: a
    gauge-aligned estimate is moved by its first pose's yaw and position first, which
    ``evo_ape`` has no option for.
    """
    metrics = json.loads((out_dir / "metrics.json").read_text())
    traj = metrics["trajectory"]
    gauge = (metrics["fusion"] or {}).get("world_frame") == "gauge"
    gt, files = out_dir / "trajectory_gt.tum", traj["files"]
    for name in estimates:
        est = out_dir / files[name]
        s = traj[name]
        aligned = evo("evo_ape", str(gt), str(est), "-a", *INTERPOLATE, cwd=tmp)
        assert s["ate_se3"]["rmse"] == pytest.approx(aligned["rmse"], rel=1e-4, abs=1e-6)
        assert s["ate_se3"]["max"] == pytest.approx(aligned["max"], rel=1e-4, abs=1e-6)
        if not gauge:
            raw = evo("evo_ape", str(gt), str(est), *INTERPOLATE, cwd=tmp)
            assert s["ate_unaligned"]["rmse"] == pytest.approx(raw["rmse"], rel=1e-4, abs=1e-6)
        checked = 0
        for seg, rpe in s["rpe_m"].items():
            if rpe is None:
                continue
            delta = ("--delta", seg, "--delta_unit", "m")
            cli = evo("evo_rpe", str(gt), str(est), *delta, *INTERPOLATE, cwd=tmp)
            assert rpe["rmse"] == pytest.approx(cli["rmse"], rel=1e-4, abs=1e-6), seg
            checked += 1
        assert checked >= 1


def test_report_agrees_with_evo_cli(handmade: Run, tmp_path: Path) -> None:
    check_against_evo(handmade.out_dir, tmp_path)
    traj = json.loads((handmade.out_dir / "metrics.json").read_text())["trajectory"]
    assert traj["fused"]["rpe_m"]["100"] is None  # 40 m of path: no 100 m segment
    assert traj["fused"]["rpe_m"]["10"] is not None

"""Broken sessions are never reported ok: a wrong T_CL, swapped IMU axes (issue 21).

One short noisy moving-start session (camera at quarter scale, seed no benchmark uses),
fused three ways through the stage: as recorded (must be ok, so the checks are not
always firing), with T_CL turned by 10° about the laser's axis, and with the IMU's x and y
axes swapped in imu0/data.csv.  The last two must come out degraded (a reason in the
metrics and a ``degraded:`` note for the runner) or fail with a ``FusionError``."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
import yaml
from fuse_run import run_fuse
from hybridnav.datasets.errors import FusionError
from hybridnav.stages.contract import degraded_reasons
from scipy.spatial.transform import Rotation


@pytest.fixture(scope="module")
def session(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from hybridnav.datasets.simulate.navigation import simulate_navigation
    from hybridnav.datasets.simulate.navigation_options import navigation_config

    config = navigation_config(duration_s=12.0, seed=4343, start="moving", image_scale=0.25)
    return simulate_navigation(config, tmp_path_factory.mktemp("trust") / "moving")


def _verdict(dataset: Path, out: Path, calibration: Path | None = None):
    """(status, reasons, degraded notes) of one fuse run; a FusionError is ``failed``."""
    try:
        metrics, ctx = run_fuse(dataset, out, calibration_file=calibration)
    except FusionError as exc:
        return "failed", [str(exc)], []
    trust = metrics["trust"]
    return trust["status"], trust["reasons"], degraded_reasons(ctx.notes)


def test_recorded_session_is_trusted(session, tmp_path):
    status, reasons, notes = _verdict(session, tmp_path / "out")
    assert status == "ok", reasons
    assert notes == []


def test_wrong_T_CL_by_10_degrees_is_not_ok(session, tmp_path):
    calib = yaml.safe_load((session / "groundtruth" / "calibration.yaml").read_text())
    T = np.array(calib["T_CL"]["data"], dtype=float).reshape(4, 4)
    T[:3, :3] = T[:3, :3] @ Rotation.from_euler("z", 10.0, degrees=True).as_matrix()
    calib["T_CL"]["data"] = T.ravel().tolist()
    wrong = tmp_path / "wrong_calibration.yaml"
    wrong.write_text(yaml.safe_dump(calib))
    status, reasons, notes = _verdict(session, tmp_path / "out", wrong)
    assert status in ("degraded", "failed") and reasons
    if status == "degraded":
        assert notes and all(n.startswith("fuse: ") for n in notes)


def test_swapped_imu_axes_are_not_ok(session, tmp_path):
    broken = tmp_path / "swapped"
    shutil.copytree(session, broken)
    csv = broken / "imu0" / "data.csv"
    lines = csv.read_text().splitlines()
    rows = [lines[0]]
    for line in lines[1:]:
        c = line.split(",")
        rows.append(",".join([c[0], c[2], c[1], c[3], c[5], c[4], c[6]]))
    csv.write_text("\n".join(rows) + "\n")
    status, reasons, _ = _verdict(broken, tmp_path / "out")
    assert status in ("degraded", "failed") and reasons

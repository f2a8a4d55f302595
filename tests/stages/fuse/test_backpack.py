"""The real cartographer backpack bag: IMU + horizontal laser, no camera."""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from hybridnav.datasets.open import open_dataset
from hybridnav.datasets.topics import BagOptions
from hybridnav.stages.contract import StageContext
from hybridnav.stages.fuse import STAGE
from hybridnav.stages.fuse.config import FuseConfig

pytestmark = pytest.mark.real

FOLDER = (
    Path(__file__).resolve().parents[3]
    / ".."
    / "shared"
    / "data"
    / "real"
    / ("cartographer-backpack-2d")
)


@pytest.fixture(scope="module")
def fused_bag(tmp_path_factory: pytest.TempPathFactory):
    if not (FOLDER / "b0-tiny.bag").is_file():
        pytest.skip(f"real recordings not found at {FOLDER.resolve()}")
    ds = open_dataset(FOLDER / "b0-tiny.bag", BagOptions(extrinsics=FOLDER / "backpack_2d.urdf"))
    out = tmp_path_factory.mktemp("backpack")
    ctx = StageContext(dataset=ds, out_dir=out, work_dir=out, config=FuseConfig())
    STAGE.run(ctx)
    return json.loads((out / "fuse_metrics.json").read_text()), ctx, out


def test_runs_with_the_factor_types_the_data_allows(fused_bag):
    metrics, ctx, out = fused_bag
    assert set(metrics["factor_types_used"]) == {"prior", "imu", "scan_matching"}
    assert metrics["factors"]["hybrid"] == metrics["factors"]["smart"] == 0
    assert any("no camera" in n for n in ctx.notes)
    assert "evaluation" not in metrics  # no ground truth in a real bag
    for name in ("trajectory_fused.tum", "trajectory_imu_only.tum", "trajectory_fused_cov.csv"):
        assert (out / name).stat().st_size > 0


def test_reports_scan_matching_residuals(fused_bag):
    sm = fused_bag[0]["scan_matching"]
    assert sm["matches"] >= 10
    # The prediction gate widens with the estimator's own velocity covariance: a real
    # walker's IMU-only prediction keeps every match (a fixed 5 cm limit did not).
    assert not any("IMU prediction" in reason for reason in fused_bag[0]["skip_reasons"])
    assert sm["icp_fitness"]["median"] > 0.8
    assert sm["icp_point_to_plane_rmse_m"]["median"] < 0.1
    # The optimised trajectory keeps to the matches: IMU and laser agree.
    assert sm["residual_planar_translation_m"]["median"] < 0.05
    assert sm["residual_yaw_deg"]["median"] < 0.5

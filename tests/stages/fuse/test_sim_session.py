"""The fuse stage on a simulated session: accuracy, output files, agreement with evo."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from evo import main_ape
from evo.core.metrics import PoseRelation
from evo.tools import file_interface
from fuse_run import NOISE_FREE, run_fuse
from hybridnav.datasets.errors import FusionError
from hybridnav.stages.fuse.metrics import associate


@pytest.fixture(scope="module")
def fused(sim_session: Path, tmp_path_factory: pytest.TempPathFactory):
    out = tmp_path_factory.mktemp("fused")
    metrics, ctx = run_fuse(sim_session, out, {**NOISE_FREE, "solver": {"method": "both"}})
    return metrics, ctx, out


def test_noise_free_session_is_recovered_to_a_millimetre_on_the_horizontal(fused):
    """Without a vertical laser the height is weakly observed here (σ grows to about
    0.2 m over the 10 s), so it is held to its claimed σ; the horizontal, which the laser
    sees, to 2 mm RMS without alignment (0.2 mm; with the scans matched only to the
    previous keyframe's, 3.1 mm)."""
    metrics, _, out = fused
    ev = metrics["evaluation"]["fused"]
    assert ev["distance_m"] > 15.0
    assert ev["ate_se3"]["rmse"] < 0.01
    gt = file_interface.read_tum_trajectory_file(str(out / "trajectory_gt.tum"))
    est = file_interface.read_tum_trajectory_file(str(out / "trajectory_fused.tum"))
    ref, est = associate(gt, est)
    error = est.positions_xyz - ref.positions_xyz
    assert np.sqrt(np.mean(np.sum(error[:, :2] ** 2, axis=1))) < 0.002
    assert np.linalg.norm(error[-1, :2]) < 0.003
    rows = (out / "trajectory_fused_cov.csv").read_text().splitlines()[1:]
    sigma_z = np.sqrt([float(row.split(",")[36]) for row in rows])
    assert np.all(np.abs(error[:, 2]) < 3.0 * sigma_z)
    used = set(metrics["factor_types_used"])
    assert {"imu", "hybrid", "scan_matching", "smart"} <= used
    assert metrics["factors"]["hybrid"] > 10


def test_batch_and_incremental_agree_on_the_session(fused):
    cmp = fused[0]["solver_comparison"]
    assert cmp["max_position_difference_m"] < 0.005
    assert cmp["max_rotation_difference_deg"] < 0.05


def test_output_files_follow_the_contract(fused):
    _, _, out = fused
    for name in ("trajectory_fused.tum", "trajectory_fused_dense.tum", "trajectory_imu_only.tum",
                 "trajectory_gt.tum"):  # fmt: skip
        traj = file_interface.read_tum_trajectory_file(str(out / name))
        assert traj.num_poses > 10 and np.all(np.diff(traj.timestamps) > 0)
    rows = (out / "trajectory_fused_cov.csv").read_text().splitlines()
    assert rows[0].startswith("#timestamp [ns],c00,")
    fused_tum = (out / "trajectory_fused.tum").read_text().splitlines()
    assert len(rows) == len(fused_tum)  # one header each, one row per keyframe
    first = rows[1].split(",")
    assert len(first) == 37 and first[0] == fused_tum[1].split()[0].replace(".", "")
    P = np.array([float(x) for x in first[1:]]).reshape(6, 6)
    np.testing.assert_allclose(P, P.T, rtol=1e-6, atol=1e-15)


def test_metrics_agree_with_evo_on_the_written_files(fused):
    metrics, _, out = fused
    gt = file_interface.read_tum_trajectory_file(str(out / "trajectory_gt.tum"))
    est = file_interface.read_tum_trajectory_file(str(out / "trajectory_fused.tum"))
    ref, est = associate(gt, est)
    ape = main_ape.ape(ref, est, PoseRelation.translation_part, align=True)
    assert ape.stats["rmse"] == pytest.approx(metrics["evaluation"]["fused"]["ate_se3"]["rmse"],
                                              rel=1e-3, abs=1e-6)  # fmt: skip


def test_imu_only_is_written_and_differs_from_the_fused(fused):
    _, _, out = fused
    imu = file_interface.read_tum_trajectory_file(str(out / "trajectory_imu_only.tum"))
    dense = file_interface.read_tum_trajectory_file(str(out / "trajectory_fused_dense.tum"))
    assert imu.num_poses == pytest.approx(dense.num_poses, rel=0.01)
    assert not np.allclose(imu.positions_xyz[-1], dense.positions_xyz[-1], atol=1e-6)


def test_scans_are_matched_to_older_keyframes_across_the_chain(fused, sim_session, tmp_path):
    """Besides the previous keyframe, each scan is matched to older ones within
    ``max_older_m`` (``older_keyframes``): more scan-matching factors than keyframe
    intervals, each reported with the consecutive ones; with none, at most one per
    interval."""
    metrics, _, _ = fused
    intervals = metrics["keyframes"] - 1
    assert metrics["factors"]["scan_matching"] > 1.5 * intervals
    assert metrics["scan_matching"]["matches"] == metrics["factors"]["scan_matching"]
    assert metrics["scan_matching"]["residual_planar_translation_m"]["p95"] < 0.01
    config = {**NOISE_FREE, "scan_matching": {**NOISE_FREE["scan_matching"], "older_keyframes": 0}}
    chain, _ = run_fuse(sim_session, tmp_path, config)
    assert 0.9 * intervals < chain["factors"]["scan_matching"] <= intervals


def test_same_inputs_give_identical_bytes(fused, sim_session: Path, tmp_path: Path):
    _, _, out = fused
    run_fuse(sim_session, tmp_path, {**NOISE_FREE, "solver": {"method": "both"}})
    for name in ("trajectory_fused.tum", "trajectory_fused_cov.csv", "fuse_metrics.json"):
        assert (tmp_path / name).read_bytes() == (out / name).read_bytes(), name


def test_without_the_imu_the_stage_names_the_unconstrained_keyframe(sim_session, tmp_path):
    """Without IMU factors some keyframes have nothing but a scan match or a few camera
    factors; GTSAM then gives up in the estimate after an update (not in the update
    itself), and that must still be the stage's one-line error, not GTSAM's text."""
    with pytest.raises(FusionError, match=r"near keyframe \d+ \(t = \d+\.\d{3} s, key x\d+\)"):
        run_fuse(sim_session, tmp_path, {"factors": {"imu": False}})

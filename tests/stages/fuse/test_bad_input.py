"""Bad input degrades the fusion visibly (counts, notes), never with a crash."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import pytest
import yaml
from fuse_run import NOISE_FREE, run_fuse

T0_NS = 1_700_000_000_000_000_000
"""The simulator's clock starts here."""


def _variant(session: Path, tmp: Path, change: Callable[[Path], None]) -> Path:
    copy = tmp / "dataset"
    shutil.copytree(session, copy)
    change(copy)
    return copy


def _rewrite_csv(path: Path, edit: Callable[[list[str]], list[str]]) -> None:
    lines = path.read_text().splitlines()
    path.write_text("\n".join([lines[0], *edit(lines[1:])]) + "\n")


def _t(line: str) -> int:
    return int(line.split(",", 1)[0])


def test_imu_gap_is_bridged_and_reported(sim_session: Path, tmp_path: Path):
    def drop(rows: list[str]) -> list[str]:
        return [r for r in rows if not T0_NS + 5_100_000_000 <= _t(r) < T0_NS + 5_400_000_000]

    ds = _variant(sim_session, tmp_path, lambda d: _rewrite_csv(d / "imu0" / "data.csv", drop))
    metrics, ctx = run_fuse(ds, tmp_path / "out", NOISE_FREE)
    assert metrics["degraded"] == {"imu: IMU gap bridged with inflated noise": 1}
    assert any("IMU gap of 0.305 s before keyframe 11" in n for n in ctx.notes)
    assert metrics["evaluation"]["fused"]["ate_se3"]["rmse"] < 0.05


def test_laser_clock_offset_leaves_keyframes_without_scans(sim_session: Path, tmp_path: Path):
    def shift(rows: list[str]) -> list[str]:
        return [f"{_t(r) + 5_000_000_000},{r.split(',', 1)[1]}" for r in rows]

    ds = _variant(sim_session, tmp_path, lambda d: _rewrite_csv(d / "scan0" / "data.csv", shift))
    metrics, _ = run_fuse(ds, tmp_path / "out", NOISE_FREE)
    without = metrics["frontend"]["keyframes_without_scan"]
    assert 8 <= without <= 12  # the first five seconds of a ten-second session
    reasons = metrics["skip_reasons"]
    assert reasons["hybrid: no scan near the image time (laser dropout or time offset)"] == without
    assert metrics["factors"]["imu"] > 0
    # The other half's scans are 5 s late: matched from the IMU's motion they find no
    # overlap or contradict it (the prediction gate), and none becomes a factor (the one
    # that did before the gate put the unaligned error at 0.87 m instead of 0.48 m).
    assert metrics["factors"]["scan_matching"] == 0
    assert reasons["scan_matching: ICP correction inconsistent with the IMU prediction"] >= 1


def test_small_scan_image_offset_is_estimated_and_reported(sim_session: Path, tmp_path: Path):
    def shift(rows: list[str]) -> list[str]:
        return [f"{_t(r) + 150_000_000},{r.split(',', 1)[1]}" for r in rows]

    ds = _variant(sim_session, tmp_path, lambda d: _rewrite_csv(d / "scan0" / "data.csv", shift))
    metrics, ctx = run_fuse(ds, tmp_path / "out", NOISE_FREE)
    # Biased towards zero (the trajectory it is read from was fitted to the late scans too).
    assert 0.05 <= metrics["scan_time_offset_estimate_s"] <= 0.2
    assert any("off the IMU clock" in n for n in ctx.notes)
    clean, _ = run_fuse(sim_session, tmp_path / "clean", NOISE_FREE)
    assert abs(clean["scan_time_offset_estimate_s"]) <= 0.01


def test_blank_and_corrupt_frames_are_counted(sim_session: Path, tmp_path: Path):
    def spoil(d: Path) -> None:
        frames = sorted((d / "cam0" / "data").glob("*.png"))
        for png in frames[40:60:5]:
            image = cv2.imread(str(png), cv2.IMREAD_UNCHANGED)
            cv2.imwrite(str(png), np.full_like(image, 128))
        frames[70].write_bytes(b"not a png")

    ds = _variant(sim_session, tmp_path, spoil)
    metrics, _ = run_fuse(ds, tmp_path / "out", NOISE_FREE)
    assert metrics["frontend"]["frames_without_features"] == 4
    assert metrics["reader_skips"]["cam0"] == 1  # the reader leaves a corrupt PNG out
    assert metrics["evaluation"]["fused"]["ate_se3"]["rmse"] < 0.05


def test_laser_dropout_skips_scan_matching(sim_session: Path, tmp_path: Path):
    def blank(d: Path) -> None:
        ranges = np.load(d / "scan0" / "ranges.npy")
        ranges[160:240] = np.nan  # scans 4 s to 6 s
        np.save(d / "scan0" / "ranges.npy", ranges)

    ds = _variant(sim_session, tmp_path, blank)
    metrics, _ = run_fuse(ds, tmp_path / "out", NOISE_FREE)
    assert metrics["skip_reasons"]["scan_matching: too few laser points"] >= 4
    assert metrics["factors"]["scan_matching"] >= 10


def test_missing_calibration_and_extrinsic(sim_session: Path, tmp_path: Path):
    def strip(d: Path) -> None:
        path = d / "scan0" / "sensor.yaml"
        data = yaml.safe_load(path.read_text())
        del data["T_BS"]
        path.write_text(yaml.safe_dump(data))

    ds = _variant(sim_session, tmp_path, strip)
    metrics, ctx = run_fuse(ds, tmp_path / "out", NOISE_FREE, calibration=False)
    assert any("scan0 has no T_BS" in n for n in ctx.notes)
    assert metrics["factors"]["hybrid"] == 0 and metrics["factors"]["scan_matching"] == 0
    assert metrics["factors"]["smart"] > 0
    assert (tmp_path / "out" / "trajectory_fused.tum").is_file()


def test_nominal_extrinsic_is_used_with_a_note(sim_session: Path, tmp_path: Path):
    metrics, ctx = run_fuse(sim_session, tmp_path / "out", NOISE_FREE, calibration=False)
    assert any("no --calibration" in n for n in ctx.notes)
    assert metrics["factors"]["hybrid"] > 0


@pytest.mark.parametrize("what", ["imu"])
def test_dataset_without_imu_is_a_fusion_error(sim_session: Path, tmp_path: Path, what: str):
    from hybridnav.datasets.errors import FusionError

    ds = _variant(sim_session, tmp_path, lambda d: shutil.rmtree(d / "imu0"))
    with pytest.raises(FusionError, match="no IMU"):
        run_fuse(ds, tmp_path / "out", NOISE_FREE)

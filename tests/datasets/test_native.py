"""The native reader on generated datasets: configs, streams, ranges, skips, ground truth."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from hybridnav.datasets.native import open_native
from hybridnav.datasets.open import open_dataset
from hybridnav.datasets.records import CameraFrame, ImuSample, LaserScan
from hybridnav.datasets.topics import BagOptions


def test_configs_and_counts(native_template: tuple[Path, dict], configs: dict) -> None:
    root = native_template[0]
    ds = open_dataset(root)
    assert ds.source_format == "native"
    assert ds.sensors == ["cam0", "scan0", "imu0"]
    assert ds.cameras["cam0"] == configs["camera"]
    assert ds.lasers["scan0"] == configs["laser"]
    assert ds.imus["imu0"] == configs["imu"]
    np.testing.assert_allclose(ds.cameras["cam0"].T_BS, configs["camera"].T_BS)
    assert ds.record_counts == {"cam0": 10, "scan0": 40, "imu0": 200}
    assert ds.sources["scan0"] == str(root / "scan0")


def test_imu_stream_exact(native_template: tuple[Path, dict]) -> None:
    root, data = native_template
    ds = open_native(root)
    samples = list(ds.imu_samples())
    assert [s.t_ns for s in samples] == data["t_imu"].tolist()
    np.testing.assert_array_equal(np.array([s.gyro for s in samples]), data["gyro"])
    np.testing.assert_array_equal(np.array([s.accel for s in samples]), data["accel"])
    arrays = ds.imu_arrays()
    assert arrays.t_ns.dtype == np.int64 and arrays.t_ns[0] == data["t_imu"][0]


def test_laser_stream_and_intensities(native_template: tuple[Path, dict]) -> None:
    root, data = native_template
    scans = list(open_native(root).scans())
    assert len(scans) == 40
    np.testing.assert_array_equal(np.array([s.ranges for s in scans]), data["ranges"])
    np.testing.assert_array_equal(scans[3].intensities, data["intensities"][3])
    assert scans[3].index == 3 and scans[3].ranges.dtype == np.float32
    np.testing.assert_allclose(scans[0].beam_times_ns[-1] - scans[0].t_ns, 80 * 1e-4 * 1e9)


def test_out_of_range_is_no_return(native_copy: Path) -> None:
    ranges = np.load(native_copy / "scan0" / "ranges.npy")
    ranges[0, :4] = [0.001, 0.1, 30.0, 30.5]  # error code, both limits (kept), beyond max
    ranges[0, 4] = np.inf
    np.save(native_copy / "scan0" / "ranges.npy", ranges)
    scan = next(open_native(native_copy).scans())
    assert np.isnan(scan.ranges[0]) and np.isnan(scan.ranges[3]) and np.isnan(scan.ranges[4])
    assert scan.ranges[1] == np.float32(0.1) and scan.ranges[2] == np.float32(30.0)


def test_ranges_are_memory_mapped(native_template: tuple[Path, dict], monkeypatch) -> None:
    """The stream must open ranges.npy with mmap_mode, never load the whole file."""
    calls = []
    real_load = np.load

    def spy(path, *args, **kwargs):
        calls.append((Path(path).name, kwargs.get("mmap_mode")))
        return real_load(path, *args, **kwargs)

    monkeypatch.setattr(np, "load", spy)
    next(open_native(native_template[0]).scans())
    assert ("ranges.npy", "r") in calls
    assert all(mode == "r" for name, mode in calls if name.endswith(".npy"))


def test_merged_stream_in_time_order(native_template: tuple[Path, dict]) -> None:
    ds = open_native(native_template[0])
    records = list(ds.stream())
    assert len(records) == 250
    t = [r.t_ns for r in records]
    assert t == sorted(t)
    kinds = {type(r) for r in records}
    assert kinds == {ImuSample, LaserScan, CameraFrame}
    only = list(ds.stream(["scan0", "cam0"]))
    assert len(only) == 50
    with pytest.raises(KeyError):
        list(ds.stream(["scan7"]))


def test_stream_is_lazy(native_copy: Path) -> None:
    """Blocks come one at a time: a problem at the end is met only when it is reached."""
    from hybridnav.datasets.csvio import read_csv_blocks
    from hybridnav.datasets.errors import DatasetError

    csv = native_copy / "imu0" / "data.csv"
    with open(csv, "a", encoding="utf-8") as fh:
        fh.write("1,2,3\n")
    blocks = read_csv_blocks(csv, 7, block_lines=50)
    assert next(blocks).t_ns.shape == (50,)
    assert next(blocks).first_line == 52
    with pytest.raises(DatasetError, match="line 202: 3 fields, expected 7"):
        list(blocks)


def test_images_lazy_grey_and_bgr(native_template: tuple[Path, dict]) -> None:
    root, data = native_template
    frames = list(open_native(root).frames())
    assert [f.t_ns for f in frames] == data["t_cam"].tolist()
    np.testing.assert_array_equal(frames[0].image(), data["images"][0])
    np.testing.assert_array_equal(frames[1].image(), data["images"][1])
    assert frames[1].image().shape == (48, 64, 3)
    assert frames[4].index == 4 and frames[4].source.endswith(f"{data['t_cam'][4]}.png")


def test_ground_truth(native_template: tuple[Path, dict]) -> None:
    gt = open_native(native_template[0]).ground_truth
    assert gt is not None and gt.states is not None and gt.T_C_L is not None
    assert len(gt.states) == 200 and gt.states.poses().shape == (200, 4, 4)
    assert gt.stand_poses is None and gt.world_ply is None


def test_no_ground_truth_folder(native_copy: Path) -> None:
    shutil.rmtree(native_copy / "groundtruth")
    assert open_native(native_copy).ground_truth is None


def test_calibration_session(calibration_template: Path) -> None:
    ds = open_dataset(calibration_template)
    assert ds.info.kind == "calibration" and ds.info.stand is not None
    assert ds.info.stand.type == "morozov2024"
    assert ds.lasers["scan0"].T_BS is None
    assert len(list(ds.scans())) == 9 and len(list(ds.frames())) == 3


def test_nan_imu_is_counted_once(native_copy: Path) -> None:
    csv = native_copy / "imu0" / "data.csv"
    lines = csv.read_text().splitlines(keepends=True)
    t = lines[5].split(",")[0]
    lines[5] = f"{t},nan,0,0,0,0,9.8\n"
    t = lines[9].split(",")[0]
    lines[9] = f"{t},0,0,0,inf,0,9.8\n"
    csv.write_text("".join(lines))
    ds = open_native(native_copy)
    assert len(list(ds.imu_samples())) == 198
    assert len(list(ds.imu_samples())) == 198
    assert [s.record for s in ds.skips] == ["line 6", "line 10"]
    assert all(s.problem == "NaN or inf in IMU sample" for s in ds.skips)


def test_bag_options_ignored_with_warning(native_template: tuple[Path, dict]) -> None:
    ds = open_dataset(native_template[0], BagOptions(imu="/imu"))
    assert any("ignored" in w for w in ds.warnings)
    assert open_dataset(native_template[0], BagOptions()).warnings == []


def test_writer_refuses_a_scan_of_the_wrong_width(tmp_path: Path, configs: dict) -> None:
    from hybridnav.datasets.layout import DatasetInfo
    from hybridnav.datasets.native_writer import NativeWriter

    with NativeWriter(tmp_path / "d", DatasetInfo(name="d", kind="navigation")) as w:
        laser = w.laser("scan0", configs["laser"])
        laser.write(1, np.ones(81))
        with pytest.raises(ValueError, match="rows of 81 values expected"):
            laser.write(2, np.ones(162))
    scans = list(open_native(tmp_path / "d").scans())
    assert [s.t_ns for s in scans] == [1]

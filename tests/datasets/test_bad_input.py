"""Issue 2 part 6: every bad input gives one line (file, record, problem) or a counted skip.

Errors are checked at the library level (the ``DatasetError`` fields) and
through ``hybridnav inspect`` -- in a subprocess for some cases, in-process
through ``cli.main`` for the rest -- asserting the exit code, a single line
on stderr without a traceback, nothing on stdout and no ``--json`` file.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import yaml
from hybridnav.datasets.bag_writer import BagWriter
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.inspect import inspect_dataset
from hybridnav.datasets.open import open_dataset
from hybridnav.datasets.records import LaserScan
from hybridnav.datasets.topics import BagOptions
from hybridnav.pipeline.cli import main


def _error(path: Path, options: BagOptions | None = None) -> DatasetError:
    """Open and inspect ``path``; return the DatasetError that must come out."""
    with pytest.raises(DatasetError) as info:
        inspect_dataset(open_dataset(path, options))
    return info.value


def _cli(args: list[str], capsys) -> tuple[int, str, str]:
    rc = main(["inspect", *args])
    out = capsys.readouterr()
    return rc, out.out, out.err


def _assert_one_line_failure(rc: int, out: str, err: str, *needles: str) -> None:
    assert rc == 2, err
    assert out == ""
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert "Traceback" not in err
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])


def _subprocess(args: list[str]) -> subprocess.CompletedProcess:
    exe = Path(sys.executable).with_name("hybridnav")
    env = {**os.environ, "COLUMNS": "200"}
    return subprocess.run(
        [str(exe), "inspect", *args], capture_output=True, text=True, env=env, timeout=120
    )


def _edit_yaml(path: Path, edit) -> None:
    data = yaml.safe_load(path.read_text())
    edit(data)
    path.write_text(yaml.safe_dump(data, sort_keys=False))


def _edit_line(path: Path, line: int, new: str) -> None:
    lines = path.read_text().splitlines(keepends=True)
    lines[line - 1] = new
    path.write_text("".join(lines))


# ---- errors, checked through a subprocess --------------------------------------------------


def test_missing_dataset_yaml_subprocess(native_copy: Path, tmp_path: Path) -> None:
    (native_copy / "dataset.yaml").unlink()
    out = tmp_path / "inspect.json"
    proc = _subprocess([str(native_copy), "--json", str(out)])
    assert proc.returncode == 2
    assert proc.stdout == ""
    assert proc.stderr.strip().count("\n") == 0 and "Traceback" not in proc.stderr
    assert f"{native_copy / 'dataset.yaml'}: missing dataset.yaml" in proc.stderr
    assert not out.exists()


def test_truncated_csv_subprocess(native_copy: Path, tmp_path: Path) -> None:
    csv = native_copy / "imu0" / "data.csv"
    raw = csv.read_bytes()
    csv.write_bytes(raw[: len(raw) - 25])
    out = tmp_path / "inspect.json"
    proc = _subprocess([str(native_copy), "--json", str(out)])
    assert proc.returncode == 2 and proc.stdout == "" and "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0
    assert f"{csv}: line 201: file ends in the middle of a line (truncated?)" in proc.stderr
    assert not out.exists()


def test_bag_without_requested_topic_subprocess(tmp_path: Path, configs: dict) -> None:
    bag = tmp_path / "nav.bag"
    with BagWriter(bag, "rosbag1") as w:
        w.imu("/imu", configs["t0"], np.zeros(3), np.array([0, 0, 9.8]), "imu")
    topics = tmp_path / "topics.yaml"
    topics.write_text("lasers:\n  scan0: /scan\n")
    out = tmp_path / "inspect.json"
    proc = _subprocess([str(bag), "--topics", str(topics), "--json", str(out)])
    assert proc.returncode == 2 and proc.stdout == "" and "Traceback" not in proc.stderr
    assert proc.stderr.strip().count("\n") == 0
    assert f"{bag}: no topic '/scan' (requested for scan0); the bag has /imu" in proc.stderr
    assert not out.exists()


# ---- errors, checked in-process ------------------------------------------------------------


def test_unknown_stand_type(calibration_template: Path, tmp_path: Path, capsys) -> None:
    root = tmp_path / "c"
    import shutil

    shutil.copytree(calibration_template, root)
    _edit_yaml(root / "dataset.yaml", lambda d: d["stand"].update(type="pyramid"))
    err = _error(root)
    assert err.path == root / "dataset.yaml" and err.record == "key 'stand'"
    assert "'pyramid'" in err.problem and "morozov2024" in err.problem
    out = tmp_path / "r.json"
    _assert_one_line_failure(*_cli([str(root), "--json", str(out)], capsys), "pyramid")
    assert not out.exists()


@pytest.mark.parametrize(
    ("sensor", "edit", "record", "problem"),
    [
        ("imu0", lambda d: d.pop("gyroscope_noise_density"), "key 'gyroscope_noise_density'",
         "required key is missing"),
        ("scan0", lambda d: d.update(num_beams="eighty"), "key 'num_beams'", "valid integer"),
        ("cam0", lambda d: d.update(resolution=[640]), "key 'resolution.1'", "required"),
        ("cam0", lambda d: d.update(intrinsics="fx"), "key 'intrinsics'", "valid tuple"),
    ],
)  # fmt: skip
def test_sensor_yaml_missing_key_or_wrong_type(
    native_copy: Path, tmp_path: Path, capsys, sensor, edit, record, problem
) -> None:
    path = native_copy / sensor / "sensor.yaml"
    _edit_yaml(path, edit)
    err = _error(native_copy)
    assert err.path == path and err.record == record and problem in err.problem
    out = tmp_path / "r.json"
    rc, so, se = _cli([str(native_copy), "--json", str(out)], capsys)
    _assert_one_line_failure(rc, so, se, str(path), record, problem)
    assert not out.exists()


@pytest.mark.parametrize(
    ("line", "problem"),
    [(10, "timestamps not increasing"), (11, "duplicate timestamp")],
)
def test_timestamps_not_increasing_or_duplicate(
    native_copy: Path, tmp_path: Path, capsys, line: int, problem: str
) -> None:
    csv = native_copy / "imu0" / "data.csv"
    rows = csv.read_text().splitlines(keepends=True)
    t_prev = int(rows[line - 2].split(",")[0])
    new_t = t_prev - 1 if "not" in problem else t_prev
    _edit_line(csv, line, f"{new_t}," + rows[line - 1].split(",", 1)[1])
    err = _error(native_copy)
    assert err.path == csv and err.record == f"line {line}" and problem in err.problem
    out = tmp_path / "r.json"
    rc, so, se = _cli([str(native_copy), "--json", str(out)], capsys)
    _assert_one_line_failure(rc, so, se, f"{csv}: line {line}: {problem}")
    assert not out.exists()


@pytest.mark.parametrize(
    "name", ["../x.png", "../../../etc/passwd", "/etc/passwd", "a/../../x.png"]
)
def test_filename_outside_dataset_refused(native_copy: Path, capsys, name: str) -> None:
    csv = native_copy / "cam0" / "data.csv"
    rows = csv.read_text().splitlines(keepends=True)
    _edit_line(csv, 4, rows[3].split(",")[0] + f",{name}\n")
    err = _error(native_copy)
    assert err.path == csv and err.record == "line 4"
    assert err.problem == f"filename {name!r} points outside the dataset"
    _assert_one_line_failure(*_cli([str(native_copy)], capsys), "points outside the dataset")


def test_symlink_leaving_dataset_refused(native_copy: Path, tmp_path: Path) -> None:
    outside = tmp_path / "secret.png"
    outside.write_bytes(b"x")
    image = sorted((native_copy / "cam0" / "data").iterdir())[2]
    image.unlink()
    image.symlink_to(outside)
    err = _error(native_copy)
    assert "points outside the dataset" in err.problem and err.record == "line 4"


@pytest.mark.parametrize(
    ("array", "problem"),
    [
        (np.zeros((40, 80), np.float32), "shape (40, 80), expected (rows, 81)"),
        (np.zeros((40, 81, 1), np.float32), "shape (40, 81, 1)"),
        (np.zeros((40, 81), np.int16), "dtype int16, expected float32"),
        (np.zeros((40, 81), np.float16), "dtype float16, expected float32"),
        (np.array([[None] * 81] * 40, dtype=object), "not a readable .npy file"),
    ],
)
def test_ranges_wrong_shape_or_dtype(native_copy: Path, capsys, array, problem) -> None:
    path = native_copy / "scan0" / "ranges.npy"
    np.save(path, array, allow_pickle=True)
    err = _error(native_copy)
    assert err.path == path and problem in err.problem
    _assert_one_line_failure(*_cli([str(native_copy)], capsys), str(path), problem)


def test_ranges_not_npy(native_copy: Path) -> None:
    path = native_copy / "scan0" / "ranges.npy"
    path.write_bytes(b"garbage")
    assert "not a readable .npy file" in _error(native_copy).problem


def test_laser_row_beyond_ranges(native_copy: Path) -> None:
    csv = native_copy / "scan0" / "data.csv"
    rows = csv.read_text().splitlines(keepends=True)
    _edit_line(csv, 7, rows[6].split(",")[0] + ",99\n")
    err = _error(native_copy)
    assert err.path == csv and err.record == "line 7" and "row 99 is not a row" in err.problem


def test_bag_topic_of_wrong_type(tmp_path: Path, configs: dict) -> None:
    bag = tmp_path / "nav.bag"
    with BagWriter(bag, "rosbag1") as w:
        w.imu("/imu", configs["t0"], np.zeros(3), np.array([0, 0, 9.8]), "imu")
    err = _error(bag, BagOptions(lasers={"scan0": "/imu"}))
    assert err.path == bag and "is sensor_msgs/msg/Imu, expected" in err.problem


@pytest.mark.parametrize("storage", ["rosbag1", "mcap", "sqlite3"])
def test_truncated_bag(tmp_path: Path, configs: dict, capsys, storage: str) -> None:
    path = tmp_path / ("nav.bag" if storage == "rosbag1" else "nav")
    scan = LaserScan(configs["t0"], np.ones(81, np.float32), -2.0, 0.05)
    with BagWriter(path, storage) as w:
        for k in range(200):
            t = configs["t0"] + k * 5_000_000
            w.imu("/imu", t, np.zeros(3), np.array([0, 0, 9.8]), "imu")
            if k % 5 == 0:
                w.scan("/scan", LaserScan(t, scan.ranges, -2.0, 0.05), 0.1, 30.0, "laser")
    target = (
        path if storage == "rosbag1" else next(p for p in path.iterdir() if p.suffix != ".yaml")
    )
    raw = target.read_bytes()
    target.write_bytes(raw[: len(raw) * 2 // 3])
    opened = target if storage == "mcap" else path
    err = _error(opened)
    assert err.path == opened and "truncated or corrupt" in err.problem
    _assert_one_line_failure(*_cli([str(opened)], capsys), "truncated or corrupt")


def test_missing_dataset(tmp_path: Path, capsys) -> None:
    _assert_one_line_failure(*_cli([str(tmp_path / "nothing")], capsys), "dataset not found")


# ---- counted skips -------------------------------------------------------------------------


def _corrupt_image(native_copy: Path, k: int, how: str) -> Path:
    image = sorted((native_copy / "cam0" / "data").iterdir())[k]
    raw = image.read_bytes()
    if how == "truncated":
        image.write_bytes(raw[: len(raw) // 2])
    elif how == "garbage":
        image.write_bytes(b"this is not a png at all")
    elif how == "empty":
        image.write_bytes(b"")
    elif how == "missing":
        image.unlink()
    else:  # intact signature and end, broken inside: found only by decoding
        image.write_bytes(raw[:8] + b"\0" * (len(raw) - 20) + raw[-12:])
    return image


@pytest.mark.parametrize(
    ("how", "problem"),
    [
        ("truncated", "corrupt PNG (truncated: no IEND chunk at the end)"),
        ("garbage", "corrupt PNG (no PNG signature)"),
        ("empty", "empty image file"),
        ("missing", "image file not found"),
        ("inside", "unreadable or corrupt image"),
    ],
)
def test_corrupt_png_is_a_counted_skip(
    native_copy: Path, tmp_path: Path, capsys, how: str, problem: str
) -> None:
    image = _corrupt_image(native_copy, 3, how)
    ds = open_dataset(native_copy)
    report = inspect_dataset(ds)
    cam = next(s for s in report.sensors if s.name == "cam0")
    assert cam.skipped == 1 and report.skipped == 1
    assert cam.records == (10 if how == "inside" else 9)
    skip = report.problems[0]
    assert skip.severity == "skip" and skip.sensor == "cam0"
    assert skip.path == str(image) and skip.record == "cam0/data.csv line 5"
    assert skip.problem == problem
    out = tmp_path / "r.json"
    rc, so, se = _cli([str(native_copy), "--json", str(out)], capsys)
    assert rc == 0 and se == "" and "skip" in so and out.is_file()


def test_nan_and_inf_imu_are_counted_skips(native_copy: Path) -> None:
    csv = native_copy / "imu0" / "data.csv"
    rows = csv.read_text().splitlines(keepends=True)
    for line, value in ((20, "nan"), (30, "inf"), (40, "-inf")):
        parts = rows[line - 1].split(",")
        parts[2] = value
        _edit_line(csv, line, ",".join(parts))
        rows = csv.read_text().splitlines(keepends=True)
    report = inspect_dataset(open_dataset(native_copy))
    imu = next(s for s in report.sensors if s.name == "imu0")
    assert imu.records == 197 and imu.skipped == 3
    assert [(p.record, p.problem) for p in report.problems if p.severity == "skip"] == [
        (f"line {n}", "NaN or inf in IMU sample") for n in (20, 30, 40)
    ]
    assert all(p.path == str(csv) for p in report.problems if p.severity == "skip")

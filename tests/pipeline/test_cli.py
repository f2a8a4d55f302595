"""The ``hybridnav`` command as a user runs it (subprocesses, the real ingest stage)."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import yaml
from hybridnav.pipeline.workspace import read_manifests

HYBRIDNAV = Path(sys.executable).parent / "hybridnav"


def _hybridnav(*args: str, cwd: Path | None = None) -> subprocess.CompletedProcess:
    return subprocess.run(
        [str(HYBRIDNAV), *args], capture_output=True, text=True, cwd=cwd, timeout=300
    )


def test_help_is_instant_because_nothing_heavy_is_imported():
    code = (
        "import sys\n"
        "from hybridnav.pipeline.cli import main\n"
        "rc = main(['--help'])\n"
        "heavy = ('numpy', 'pydantic', 'distributed', 'dask', 'cv2', 'gtsam', 'open3d',"
        " 'hybridnav.pipeline.runner', 'hybridnav.datasets.', 'hybridnav.stages')\n"
        "light = ('hybridnav.datasets.errors',)\n"
        "print(sorted(m for m in sys.modules if m.startswith(heavy) and m not in light), rc)\n"
    )
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert done.stdout.strip().splitlines()[-1] == "[] 0", done.stdout + done.stderr
    assert "run" in done.stdout


def test_version():
    done = _hybridnav("--version")
    assert done.returncode == 0
    assert done.stdout.startswith("hybridnav 0.")


def test_run_ingest_on_a_batch_with_a_broken_dataset(make_dataset, tmp_path):
    nav = make_dataset("nav")
    cal = make_dataset("cal", kind="calibration")
    broken = make_dataset("broken")
    (broken / "imu0" / "sensor.yaml").write_text("rate_hz: 200\n")
    sorted((nav / "cam0" / "data").iterdir())[3].write_bytes(b"not a png")
    done = _hybridnav(
        "run", "data/nav", "data/broken", "data/cal", "--out", "out", "--stages", "ingest",
        cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 1, done.stdout + done.stderr
    rows = {line.split()[1]: line for line in done.stdout.splitlines() if "data/" in line}
    assert set(rows) == {"data/nav", "data/broken", "data/cal"}
    assert "FAILED" in rows["data/broken"] and "ok" not in rows["data/broken"].split("│")[2]
    assert "gyroscope_noise_" in done.stdout, "the error line should name the missing key"
    cells = [c.strip() for c in rows["data/nav"].split("│")]
    assert (cells[2], cells[6]) == ("ok", "1"), "status ok, one skipped record (the bad PNG)"
    notes = read_manifests(tmp_path / "out" / "nav")["ingest"].notes
    assert notes[0] == "1 record skipped (see inspect.json)"
    for name, ds in (("nav", nav), ("cal", cal)):
        report = json.loads((tmp_path / "out" / name / "inspect.json").read_text())
        assert report["dataset"] == name
        manifest = read_manifests(tmp_path / "out" / name)["ingest"]
        assert manifest.data_duration_s is not None and manifest.data_duration_s > 0.9
        assert ds.is_dir()
    config = yaml.safe_load((tmp_path / "out" / "nav" / "config.yaml").read_text())
    assert config["ingest"]["decode_images"] is False
    assert not (tmp_path / "out" / "broken").exists()
    again = _hybridnav("run", "data/nav", "--out", "out", "--stages", "ingest", cwd=tmp_path)
    assert again.returncode == 0
    assert " 0 │      1 │" in again.stdout, again.stdout


def test_config_error_is_one_line_and_nothing_runs(make_dataset, tmp_path):
    make_dataset("nav")
    (tmp_path / "run.yaml").write_text("ingest:\n  decode_images: false\n  decode_imagez: 1\n")
    done = _hybridnav(
        "run", "data/nav", "--out", "out", "--stages", "ingest", "--config", "run.yaml",
        cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 2
    assert done.stderr.strip() == (
        "error: run.yaml: line 3, key 'ingest.decode_imagez': unknown key "
        "(known keys: decode_images, bag, bag_file)"
    )
    assert not (tmp_path / "out").exists()


def test_run_on_a_dask_local_cluster_started_by_the_command(make_dataset, tmp_path):
    make_dataset("one")
    make_dataset("two")
    done = _hybridnav(
        "run", "data/one", "data/two", "--out", "out", "--stages", "ingest",
        "--executor", "dask", "--workers", "2",
        cwd=tmp_path,
    )  # fmt: skip
    assert done.returncode == 0, done.stdout + done.stderr
    for name in ("one", "two"):
        assert (tmp_path / "out" / name / "inspect.json").is_file()

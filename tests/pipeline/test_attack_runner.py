"""Issue 23, runner side: never lose a user's data, never let an output folder be a weapon.

Each test is one attack of the issue (numbers in the names refer to its list);
docs/decisions/23-attack-suite.md records which ones were seen failing on main.
"""

from __future__ import annotations

import contextlib
import errno
import json
import os
import subprocess
import time
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
import rerun as rr
import yaml
from conftest import write_dataset
from hybridnav.datasets.errors import ConfigError, InputError
from hybridnav.pipeline.cli import main
from hybridnav.pipeline.cli_run import batch_exit_code
from hybridnav.pipeline.runner import run_job
from hybridnav.pipeline.workspace import MANIFEST_DIR, manifest_path, outputs_intact, read_manifest
from hybridnav.reports.rerun_log import write_bytes
from runner_helpers import run_toy, toy_specs
from toy_stages import UNTRUSTED_REGISTRY


@contextlib.contextmanager
def _tmpfs(folder: Path, size: str, *options: str) -> Iterator[Path]:
    """A small tmpfs at ``folder`` (root only: skipped elsewhere)."""
    folder.mkdir(parents=True, exist_ok=True)
    opts = ",".join((f"size={size}", *options))
    done = subprocess.run(["mount", "-t", "tmpfs", "-o", opts, "tmpfs", str(folder)], check=False)
    if done.returncode != 0:
        pytest.skip("cannot mount a tmpfs here (needs root)")
    try:
        yield folder
    finally:
        subprocess.run(["umount", "-l", str(folder)], check=False)


def _fill(folder: Path) -> None:
    """Fill the file system of ``folder`` to the last byte."""
    with open(folder / "filler", "wb") as fh, contextlib.suppress(OSError):
        while True:
            fh.write(b"\0" * 65536)
            fh.flush()


def test_1_a_crafted_manifest_deletes_nothing_outside_out(make_dataset, tmp_path: Path) -> None:
    ds, out = make_dataset("nav"), tmp_path / "out"
    assert run_toy(ds, out).ok
    victims = [tmp_path / "victim_abs.txt", tmp_path / "victim_rel.txt"]
    for v in victims:
        v.write_text("user data\n")
    path = manifest_path(out / "nav", "count")
    manifest = json.loads(path.read_text())
    manifest["outputs"][str(victims[0])] = "0" * 64
    manifest["outputs"]["../../victim_rel.txt"] = "0" * 64
    manifest["key"] = "stale"  # so that the stage reruns and "removes old outputs"
    path.write_text(json.dumps(manifest))
    assert run_toy(ds, out).ok
    assert all(v.read_text() == "user data\n" for v in victims)


def test_1_a_symlinked_output_folder_is_not_written_through(make_dataset, tmp_path) -> None:
    ds, out = make_dataset("nav"), tmp_path / "out"
    assert run_toy(ds, out, stages=["count"]).ok
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / "nav" / "plots").symlink_to(elsewhere)
    result = run_toy(ds, out, stages=["scan_stats"])
    assert not result.ok and "outside" in (result.error or "")
    assert list(elsewhere.iterdir()) == []


def test_1_a_symlinked_manifest_folder_is_refused(make_dataset, tmp_path) -> None:
    ds, out = make_dataset("nav"), tmp_path / "out"
    elsewhere = tmp_path / "elsewhere"
    elsewhere.mkdir()
    (out / "nav").mkdir(parents=True)
    (out / "nav" / MANIFEST_DIR).symlink_to(elsewhere)
    result = run_toy(ds, out)
    assert not result.ok and "symbolic link" in (result.error or "")
    assert list(elsewhere.iterdir()) == []


def test_5_two_datasets_of_one_name_are_refused_before_any_work(make_dataset, tmp_path):
    a = write_dataset(tmp_path / "a" / "nav")
    b = write_dataset(tmp_path / "b" / "nav")  # another folder, the same name
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match="also that of"):
        toy_specs([a, b], out)
    assert not out.exists()


def test_6_out_that_makes_out_name_the_dataset_is_refused(make_dataset) -> None:
    ds = make_dataset("nav")
    with pytest.raises(ConfigError, match="overlaps this input dataset"):
        toy_specs([ds], ds.parent)  # OUT/nav is the dataset itself


def test_6_out_inside_the_dataset_is_refused(make_dataset) -> None:
    ds = make_dataset("groundtruth", kind="calibration")
    before = sorted(p.relative_to(ds) for p in ds.rglob("*"))
    with pytest.raises(ConfigError, match="inside the input dataset"):
        toy_specs([ds], ds)
    assert sorted(p.relative_to(ds) for p in ds.rglob("*")) == before


def test_6_a_job_on_its_own_never_writes_into_its_input(make_dataset, tmp_path) -> None:
    ds = make_dataset("nav")
    spec = toy_specs([ds], tmp_path / "out")[0]
    result = run_job(type(spec)(**{**spec.__dict__, "out": str(ds.parent)}))
    assert not result.ok and "inputs are never modified" in (result.error or "")


@pytest.mark.parametrize(
    ("T", "problem"),
    [
        (np.diag([2.0, 1.0, 1.0, 1.0]), "not a rigid"),
        (np.full((4, 4), np.nan), "NaN"),
    ],
)
def test_calibration_is_validated_up_front(make_dataset, tmp_path, T, problem) -> None:
    calib = tmp_path / "calibration.yaml"
    calib.write_text(yaml.safe_dump({"T_CL": {"rows": 4, "cols": 4, "data": T.ravel().tolist()}}))
    out = tmp_path / "out"
    with pytest.raises(ConfigError, match=problem):
        toy_specs([make_dataset("nav")], out, calibration=calib)
    assert not out.exists()


@pytest.mark.parametrize("value", [",,", "", "ingest,,fuse", "ingest,ingest"])
def test_stages_parsed_strictly(make_dataset, tmp_path, capsys, value) -> None:
    rc = main(["run", str(make_dataset("nav")), "--out", str(tmp_path / "out"), "--stages", value])
    err = capsys.readouterr().err
    assert rc == 2 and "--stages" in err and "Traceback" not in err
    assert not (tmp_path / "out").exists()


def test_out_that_is_a_file_or_below_one_is_one_line(make_dataset, tmp_path) -> None:
    ds, file = make_dataset("nav"), tmp_path / "file"
    file.write_text("x")
    for out in (file, file / "below"):
        with pytest.raises(ConfigError, match="file"):
            toy_specs([ds], out)


def test_8_read_only_out_is_one_line_before_any_work(make_dataset, tmp_path) -> None:
    ds = make_dataset("nav")
    with _tmpfs(tmp_path / "ro", "1m", "ro") as ro, pytest.raises(ConfigError, match="read-only"):
        toy_specs([ds], ro / "out")


def test_8_disk_full_ends_fast_with_one_line_and_earlier_outputs_intact(make_dataset, tmp_path):
    ds = make_dataset("nav", scans=400)
    with _tmpfs(tmp_path / "small", "512k") as small:
        out = small / "out"
        assert run_toy(ds, out).ok
        before = read_manifest(out / "nav", "scan_stats")
        old = (out / "nav" / "scan_stats.csv").read_bytes()
        _fill(small)
        config = tmp_path / "run.yaml"
        config.write_text("scan_stats: {scale: 2.0}\n")
        t0 = time.perf_counter()
        result = run_toy(ds, out, config=config)
        assert time.perf_counter() - t0 < 30
        assert not result.ok and result.traceback is None
        assert "no space left" in (result.error or "") and "\n" not in (result.error or "")
        assert (out / "nav" / "scan_stats.csv").read_bytes() == old
        assert before is not None and outputs_intact(out / "nav", before)


def test_8_rerun_writer_on_a_full_disk_raises_instead_of_hanging(tmp_path) -> None:
    """The recording's bytes are written by this process (``write_bytes``), never by
    rerun's file-sink thread, which deadlocked in ``disconnect`` on a full disk."""
    with _tmpfs(tmp_path / "small", "256k") as small:
        rec = rr.RecordingStream("t", recording_id="disk-full", send_properties=False)
        memory = rec.memory_recording()
        t0 = time.perf_counter()
        try:
            for _ in range(40):
                rec.log("p", rr.Points3D(np.random.default_rng(0).random((20000, 3))))
            with pytest.raises(OSError) as raised:
                write_bytes(small / "recording.rrd", memory.drain_as_bytes())
            assert raised.value.errno == errno.ENOSPC
        finally:
            rec.disconnect()
        assert time.perf_counter() - t0 < 30


def test_exit_code_untrustworthy_calibration_is_3(make_dataset, tmp_path) -> None:
    ds = make_dataset("cal", kind="calibration")
    specs = toy_specs([ds], tmp_path / "out", registry=UNTRUSTED_REGISTRY)
    result = run_job(specs[0])
    assert not result.ok and result.exit_code == 3
    assert batch_exit_code([result], own_codes=True) == 3
    assert batch_exit_code([result]) == 1  # `run`: 1 when a dataset failed (README)


def test_exit_code_nothing_applicable_is_2_with_a_line(make_dataset, tmp_path, capsys) -> None:
    result = run_toy(make_dataset("nav"), tmp_path / "out", stages=["calonly"])
    assert result.ok and result.not_applicable == ("calonly",)
    assert batch_exit_code([result]) == 2
    assert "does not apply" in capsys.readouterr().err


def test_one_file_mode_for_every_output(make_dataset, tmp_path) -> None:
    out = tmp_path / "out"
    assert run_toy(make_dataset("nav"), out).ok
    mask = os.umask(0)
    os.umask(mask)
    modes = {
        p.relative_to(out).as_posix(): p.stat().st_mode & 0o777
        for p in (out / "nav").rglob("*")
        if p.is_file() and ".lock" not in p.name
    }
    assert modes and set(modes.values()) == {0o666 & ~mask}, modes


def test_7_simulate_keeps_a_folder_of_user_files(tmp_path, capsys) -> None:
    folder = tmp_path / "mine"
    folder.mkdir()
    (folder / "thesis.tex").write_text("years of work")
    file = tmp_path / "notes.txt"
    file.write_text("notes")
    for target in (folder, file):
        rc = main(["simulate", "navigation", str(target), "--duration", "1"])
        assert rc == 2 and "--force" in capsys.readouterr().err
    assert (folder / "thesis.tex").read_text() == "years of work"
    assert file.read_text() == "notes"


def test_tracebacks_simulate_into_dot_is_one_line(tmp_path, capsys, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)
    (tmp_path / "keep.txt").write_text("x")
    assert main(["simulate", "navigation", ".", "--duration", "1"]) == 2
    assert "Traceback" not in capsys.readouterr().err
    assert (tmp_path / "keep.txt").exists()


def test_misleading_calibrate_on_a_navigation_session_exits_2(make_dataset, tmp_path, capsys):
    rc = main(["calibrate", str(make_dataset("nav")), "--out", str(tmp_path / "out")])
    assert rc == 2 and "does not apply to nav" in capsys.readouterr().err


def test_tracebacks_a_truncated_tum_file_is_bad_input(tmp_path) -> None:
    from hybridnav.stages.fuse.metrics import read_tum

    path = tmp_path / "trajectory_fused.tum"
    path.write_text("0.0 0 0 0 0 0 0 1\n0.1 0 0 0 0 0 0\n")  # the last line cut short
    with pytest.raises(InputError, match="not a readable TUM trajectory"):
        read_tum(path)


def test_4_inspect_tables_never_print_escapes_raw() -> None:
    """A bag's dataset or topic name reaches ``inspect``'s tables escaped, never raw."""
    import io

    from hybridnav.pipeline.cli_inspect import _table
    from rich.console import Console

    out = io.StringIO()
    Console(file=out, force_terminal=False, width=200).print(
        _table("sensors", ("name", "kind"), [("\x1b[2Jcam0\x07", "camera")])
    )
    assert "\x1b" not in out.getvalue() and "\x07" not in out.getvalue()
    assert "cam0" in out.getvalue()

"""Caching: what reruns when what changes, and that nothing unverified is trusted."""

from __future__ import annotations

import json
import os
from pathlib import Path

import pytest
from hybridnav.datasets.errors import ConfigError
from hybridnav.pipeline.cache import SMALL_FILE_BYTES
from hybridnav.pipeline.runner import run_job
from hybridnav.pipeline.workspace import (
    WORK_DIR,
    locked,
    manifest_path,
    outputs_intact,
    read_manifests,
)
from runner_helpers import output_files, run_toy, statuses, toy_specs
from toy_stages import SLOPPY_REGISTRY


def _config(tmp_path: Path, text: str, name: str = "run.yaml") -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def test_first_run_runs_everything_second_reuses_it(make_dataset, tmp_path):
    ds = make_dataset("nav")
    out = tmp_path / "out"
    first = run_toy(ds, out)
    assert first.ok, first.error
    assert statuses(first) == {"count": "run", "scan_stats": "run", "summary": "run"}
    second = run_toy(ds, out)
    assert statuses(second) == {"count": "cached", "scan_stats": "cached", "summary": "cached"}
    files = output_files(out / "nav")
    assert {"counts.json", "scan_stats.csv", "plots/n.txt", "summary.json", "config.yaml"} <= set(
        files
    )
    assert json.loads(files["counts.json"]) == {"cam0": 10, "imu0": 200, "scan0": 40}


def test_same_inputs_give_byte_identical_outputs(make_dataset, tmp_path):
    ds = make_dataset("nav")
    run_toy(ds, tmp_path / "a")
    run_toy(ds, tmp_path / "b")
    a, b = output_files(tmp_path / "a" / "nav"), output_files(tmp_path / "b" / "nav")
    assert a == b
    keys_a = {k: m.key for k, m in read_manifests(tmp_path / "a" / "nav").items()}
    keys_b = {k: m.key for k, m in read_manifests(tmp_path / "b" / "nav").items()}
    assert keys_a == keys_b


def test_config_change_reruns_that_stage_and_downstream_only(make_dataset, tmp_path):
    ds = make_dataset("nav")
    out = tmp_path / "out"
    run_toy(ds, out)
    before = output_files(out / "nav")
    cfg = _config(tmp_path, "scan_stats:\n  scale: 2.0\n")
    changed = run_toy(ds, out, config=cfg)
    assert statuses(changed) == {"count": "cached", "scan_stats": "run", "summary": "run"}
    after = output_files(out / "nav")
    assert after["counts.json"] == before["counts.json"]
    assert after["scan_stats.csv"] != before["scan_stats.csv"]
    cfg_summary = _config(tmp_path, "scan_stats:\n  scale: 2.0\nsummary:\n  digits: 2\n", "b.yaml")
    last = run_toy(ds, out, config=cfg_summary)
    assert statuses(last) == {"count": "cached", "scan_stats": "cached", "summary": "run"}
    assert "scale: 2.0" in (out / "nav" / "config.yaml").read_text()


def test_dataset_change_reruns_everything(make_dataset, tmp_path):
    ds = make_dataset("nav", scans=120)
    out = tmp_path / "out"
    run_toy(ds, out)
    (ds / "dataset.yaml").write_text("name: nav\nkind: navigation\nnotes: edited\n")
    assert set(statuses(run_toy(ds, out)).values()) == {"run"}
    big = ds / "scan0" / "ranges.npy"
    st = big.stat()
    assert st.st_size > SMALL_FILE_BYTES, "this part tests the size+mtime rule"
    os.utime(big, ns=(st.st_atime_ns, st.st_mtime_ns + 1_000_000))
    assert set(statuses(run_toy(ds, out)).values()) == {"run"}
    assert set(statuses(run_toy(ds, out)).values()) == {"cached"}


def test_calibration_file_content_enters_the_key(make_dataset, tmp_path):
    ds = make_dataset("nav")
    out = tmp_path / "out"
    calib = tmp_path / "calibration.yaml"
    calib.write_text("T_CL: {rows: 4, cols: 4, data: [1,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}\n")
    run_toy(ds, out, calibration=calib)
    assert set(statuses(run_toy(ds, out, calibration=calib)).values()) == {"cached"}
    calib.write_text("T_CL: {rows: 4, cols: 4, data: [1,0,0,0.1, 0,1,0,0, 0,0,1,0, 0,0,0,1]}\n")
    assert set(statuses(run_toy(ds, out, calibration=calib)).values()) == {"run"}
    manifest = read_manifests(out / "nav")["count"]
    assert "calibration" in manifest.inputs


def test_tampered_or_unmanifested_outputs_are_recomputed(make_dataset, tmp_path):
    ds = make_dataset("nav")
    out = tmp_path / "out"
    run_toy(ds, out)
    good = output_files(out / "nav")
    stats = out / "nav" / "scan_stats.csv"
    stats.write_bytes(stats.read_bytes()[:40])
    rerun = run_toy(ds, out)
    assert statuses(rerun) == {"count": "cached", "scan_stats": "run", "summary": "cached"}
    assert output_files(out / "nav") == good
    manifest_path(out / "nav", "count").unlink()
    assert statuses(run_toy(ds, out))["count"] == "run"


def test_stages_selection_adds_needs_and_skips_others(make_dataset, tmp_path):
    ds = make_dataset("nav")
    out = tmp_path / "out"
    only_count = run_toy(ds, out, stages=["count"])
    assert statuses(only_count) == {"count": "run"}
    assert not (out / "nav" / "scan_stats.csv").exists()
    with_needs = run_toy(ds, out, stages=["summary"])
    assert statuses(with_needs) == {"count": "cached", "scan_stats": "run", "summary": "run"}


def test_stages_of_another_kind_are_left_out(make_dataset, tmp_path):
    nav = make_dataset("nav")
    cal = make_dataset("cal", kind="calibration")
    out = tmp_path / "out"
    nav_result = run_toy(nav, out, stages=["calonly", "summary"])
    assert "calonly" not in statuses(nav_result)
    assert nav_result.not_applicable == ("calonly",)
    cal_result = run_toy(cal, out)
    assert statuses(cal_result) == {
        "count": "run",
        "scan_stats": "run",
        "calonly": "run",
        "summary": "run",
    }
    assert read_manifests(out / "cal")["summary"].inputs.keys() >= {"stage:calonly"}


def test_manifest_records_cost_duration_notes_and_config(make_dataset, tmp_path):
    ds = make_dataset("nav")
    out = tmp_path / "out"
    run_toy(ds, out)
    manifests = read_manifests(out / "nav")
    assert list(manifests) == ["count", "scan_stats", "summary"]
    count = manifests["count"]
    assert count.cost.wall_s > 0 and count.cost.peak_rss_mb > 10
    assert count.notes == ["250 records"]
    assert abs(count.data_duration_s - 0.995) < 1e-9
    assert manifests["summary"].data_duration_s == count.data_duration_s
    assert manifests["scan_stats"].config == {"scale": 1.0, "pause_s": 0.0, "marker": None}
    raw = json.loads(manifest_path(out / "nav", "count").read_text())
    assert set(raw) >= {"stage", "code", "key", "inputs", "outputs", "cost", "notes"}
    assert set(raw["cost"]) == {"wall_s", "cpu_s", "peak_rss_mb"}
    assert raw["outputs"]["counts.json"] == _sha256(out / "nav" / "counts.json")


def _sha256(path: Path) -> str:
    import hashlib

    return hashlib.sha256(path.read_bytes()).hexdigest()


def test_a_busy_output_folder_is_refused(make_dataset, tmp_path):
    ds = make_dataset("nav")
    out = tmp_path / "out"
    with locked(out / "nav"):
        result = run_job(toy_specs([ds], out)[0])
    assert not result.ok
    assert "another job is writing" in result.error


def test_promised_outputs_and_reserved_names_are_checked(make_dataset, tmp_path):
    ds = make_dataset("nav")
    out = tmp_path / "out"
    ok = run_toy(ds, out, registry=SLOPPY_REGISTRY)
    assert ok.ok and (out / "nav" / "figures" / "a.png").is_file()
    good = read_manifests(out / "nav")["sloppy"]
    for text, problem in (
        ("sloppy:\n  write: [notes.txt]\n", "did not write figures/*.png"),
        ("sloppy:\n  write: [figures/b.png, config.yaml]\n", "wrote config.yaml, a name reserved"),
    ):
        cfg = _config(tmp_path, text)
        failed = run_toy(ds, out, config=cfg, registry=SLOPPY_REGISTRY)
        assert not failed.ok
        assert failed.error.startswith("stage sloppy: ") and problem in failed.error
        assert statuses(failed) == {"count": "cached", "sloppy": "failed"}
        assert read_manifests(out / "nav")["sloppy"] == good, "the last good run stays valid"
        assert outputs_intact(out / "nav", good)
        assert not any((out / "nav" / WORK_DIR).iterdir())
        assert not (out / "nav" / "notes.txt").exists()


def test_an_out_folder_inside_the_dataset_is_refused(make_dataset):
    # Issue 23 item 6: outputs written into an input modify it; refused before any work.
    ds = make_dataset("nav")
    with pytest.raises(ConfigError, match="inside the input dataset"):
        run_toy(ds, ds / "out")
    assert not (ds / "out").exists()

"""The run config: YAML and TOML, every key checked, effective config saved."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml
from hybridnav.datasets.errors import ConfigError
from hybridnav.pipeline.runner import run_job
from runner_helpers import toy_specs


def _write(tmp_path: Path, name: str, text: str) -> Path:
    path = tmp_path / name
    path.write_text(text)
    return path


def _error(make_dataset, tmp_path: Path, config: Path) -> str:
    with pytest.raises(ConfigError) as info:
        toy_specs([make_dataset("nav")], tmp_path / "out", config=config)
    return str(info.value)


def test_unknown_nested_key_in_yaml_names_file_line_and_key(make_dataset, tmp_path):
    cfg = _write(tmp_path, "run.yaml", "count: {}\nscan_stats:\n  scale: 2\n  scal: 3\n")
    message = _error(make_dataset, tmp_path, cfg)
    assert message == (
        f"{cfg}: line 4, key 'scan_stats.scal': unknown key (known keys: scale, pause_s, marker)"
    )


def test_unknown_stage_section_is_rejected(make_dataset, tmp_path):
    cfg = _write(tmp_path, "run.yaml", "count: {}\nfusion:\n  x: 1\n")
    message = _error(make_dataset, tmp_path, cfg)
    assert message.startswith(f"{cfg}: line 2, key 'fusion': unknown key (known keys: count,")


def test_unknown_key_in_toml(make_dataset, tmp_path):
    cfg = _write(tmp_path, "run.toml", "[scan_stats]\nscale = 2.0\nscael = 1\n")
    assert "key 'scan_stats.scael': unknown key" in _error(make_dataset, tmp_path, cfg)


def test_wrong_type_is_rejected(make_dataset, tmp_path):
    cfg = _write(tmp_path, "run.yaml", "scan_stats:\n  scale: big\n")
    message = _error(make_dataset, tmp_path, cfg)
    assert "line 2, key 'scan_stats.scale'" in message and "valid number" in message


def test_malformed_files_and_unknown_formats(make_dataset, tmp_path):
    bad_yaml = _write(tmp_path, "bad.yaml", "scan_stats:\n  scale: [1,\n")
    assert "invalid YAML" in _error(make_dataset, tmp_path, bad_yaml)
    bad_toml = _write(tmp_path, "bad.toml", "[scan_stats\n")
    assert "invalid TOML" in _error(make_dataset, tmp_path, bad_toml)
    ini = _write(tmp_path, "run.ini", "[x]\n")
    assert "unknown config format '.ini'" in _error(make_dataset, tmp_path, ini)
    assert "config file not found" in _error(make_dataset, tmp_path, tmp_path / "none.yaml")


def test_yaml_and_toml_give_the_same_effective_config_and_keys(make_dataset, tmp_path):
    ds = make_dataset("nav")
    y = _write(tmp_path, "run.yaml", "scan_stats:\n  scale: 2.5\nsummary:\n  digits: 3\n")
    t = _write(tmp_path, "run.toml", "[scan_stats]\nscale = 2.5\n[summary]\ndigits = 3\n")
    ry = run_job(toy_specs([ds], tmp_path / "y", config=y)[0])
    rt = run_job(toy_specs([ds], tmp_path / "t", config=t)[0])
    assert ry.ok and rt.ok
    saved_y = (tmp_path / "y" / "nav" / "config.yaml").read_text()
    assert saved_y == (tmp_path / "t" / "nav" / "config.yaml").read_text()
    saved = yaml.safe_load(saved_y)
    assert saved["scan_stats"] == {"scale": 2.5, "pause_s": 0.0, "marker": None}
    assert saved["summary"] == {"digits": 3}
    assert list(saved) == ["count", "scan_stats", "calonly", "summary"]


def test_relative_paths_are_relative_to_the_config_file(make_dataset, tmp_path):
    (tmp_path / "conf").mkdir()
    cfg = _write(tmp_path / "conf", "run.yaml", "scan_stats:\n  marker: flag.txt\n")
    spec = toy_specs([make_dataset("nav")], tmp_path / "out", config=cfg)[0]
    assert spec.config["scan_stats"]["marker"] == str(tmp_path / "conf" / "flag.txt")


def test_unknown_stage_in_selection_is_rejected(make_dataset, tmp_path):
    with pytest.raises(ConfigError, match="--stages: no stage 'fuse' \\(known: count,"):
        toy_specs([make_dataset("nav")], tmp_path / "out", stages=["fuse"])

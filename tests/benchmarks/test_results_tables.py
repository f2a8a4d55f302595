"""Benchmark result files and the tables generated from them (issue 20: figures as data)."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hybridnav.benchmarks import tables
from hybridnav.benchmarks.results import config_digest, read_result, write_result


def test_write_result_records_commit_date_machine_digest_and_figures(tmp_path: Path) -> None:
    figures = {"a": np.float64(1.5), "b": [np.int64(2), math.nan], "c": {"d": (1, 2)}}
    path = write_result("bench_x", figures, {"runs": 3}, results_dir=tmp_path)
    assert path == tmp_path / "bench_x.json"
    record = json.loads(path.read_text())
    assert set(record) >= {"commit", "date", "machine", "config_digest", "figures"}
    assert len(record["commit"]) == 40
    assert record["date"].endswith("+00:00")
    assert record["machine"]["cores"] >= 1
    assert record["machine"]["cpu_model"]
    assert record["figures"] == {"a": 1.5, "b": [2, None], "c": {"d": [1, 2]}}
    assert record["config_digest"] == config_digest({"runs": 3}) != config_digest({"runs": 4})
    assert read_result("bench_x", tmp_path) == record
    assert read_result("bench_missing", tmp_path) is None
    assert not list(tmp_path.glob(".*.tmp"))


def _page(tmp_path: Path) -> Path:
    page = tmp_path / "docs" / "page.md"
    page.parent.mkdir()
    block = "<!-- results:demo_cost:begin -->\ntyped by hand\n<!-- results:demo_cost:end -->\n"
    page.write_text("# Page\n\n" + block)
    return page


def test_tables_come_from_the_result_files_and_check_finds_stale_ones(tmp_path: Path) -> None:
    results = tmp_path / "results"
    stage = {"wall_s": 1.25, "cpu_s": 1.0, "peak_rss_mb": 300.0, "time_over_real_time": 0.02}
    write_result("bench_demo", {"stages": {"demo-navigation": {"fuse": stage}}}, {}, results)
    page = _page(tmp_path)
    assert tables.regenerate([page], tmp_path, check=True, results_dir=results) == [page]
    assert "typed by hand" in page.read_text()  # --check changes nothing
    assert tables.regenerate([page], tmp_path, check=False, results_dir=results) == [page]
    text = page.read_text()
    assert "typed by hand" not in text
    assert "| demo-navigation | fuse | 1.25 | 1.00 | 300 | 0.020 |" in text
    assert "(../results/bench_demo.json)" not in text  # links go to benchmarks/results
    assert "](../benchmarks/results/bench_demo.json)" in text
    assert tables.regenerate([page], tmp_path, check=True, results_dir=results) == []


def test_a_missing_result_says_so_and_an_unknown_table_is_refused(tmp_path: Path) -> None:
    page = _page(tmp_path)
    tables.regenerate([page], tmp_path, check=False, results_dir=tmp_path / "none")
    assert "Not measured yet" in page.read_text()
    page.write_text("<!-- results:nonsense:begin -->\n<!-- results:nonsense:end -->\n")
    with pytest.raises(KeyError, match="unknown results table 'nonsense'"):
        tables.regenerate([page], tmp_path, check=True, results_dir=tmp_path)

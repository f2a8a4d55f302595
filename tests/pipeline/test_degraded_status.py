"""A stage that does not trust its result: the dataset is ``degraded``, never a plain ok."""

from __future__ import annotations

from hybridnav.pipeline.cli_display import summary_table
from hybridnav.pipeline.cli_run import DEGRADED_EXIT_CODE
from hybridnav.pipeline.cli_run import batch_exit_code as exit_code
from hybridnav.stages.contract import degraded_reasons
from rich.console import Console
from runner_helpers import run_toy, statuses
from toy_degraded import REGISTRY


def _table_text(results) -> str:
    console = Console(width=200, record=True)
    console.print(summary_table(results))
    return console.export_text()


def test_degraded_note_makes_the_job_degraded_with_its_reason(make_dataset, tmp_path):
    ds = make_dataset("nav")
    result = run_toy(ds, tmp_path / "out", registry=REGISTRY)
    assert result.ok and result.status == "degraded"
    assert result.degraded == ("doubtful: the estimate diverged",)
    assert exit_code([result]) == DEGRADED_EXIT_CODE != 0
    text = _table_text([result])
    assert "degraded" in text and "the estimate diverged" in text and " ok " not in text
    again = run_toy(ds, tmp_path / "out", registry=REGISTRY)
    assert statuses(again) == {"count": "cached", "doubtful": "cached"}
    assert again.status == "degraded", "a cached untrusted result stays untrusted"


def test_ok_and_failed_keep_their_exit_codes(make_dataset, tmp_path):
    ok = run_toy(make_dataset("nav"), tmp_path / "out", stages=["count"])
    assert ok.status == "ok" and exit_code([ok]) == 0
    failed = run_toy(tmp_path / "missing", tmp_path / "out")
    assert failed.status == "failed" and exit_code([ok, failed]) == 1
    assert exit_code([ok]) == 0


def test_degraded_reasons_read_only_marked_notes():
    assert degraded_reasons(["x", "degraded: a", "not degraded: b"]) == ["a"]

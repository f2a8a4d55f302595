"""A stand session's sensors record a few scans per view: no rate warning for them."""

from __future__ import annotations

from pathlib import Path

from hybridnav.datasets.inspect import inspect_dataset
from hybridnav.datasets.native import open_native


def test_stand_session_has_no_spurious_rate_warning(calibration_template: Path) -> None:
    ds = open_native(calibration_template)
    assert ds.info.kind == "calibration"
    report = inspect_dataset(ds)
    rates = {s.name: (s.rate_hz, s.nominal_rate_hz) for s in report.sensors}
    assert any(abs(r / n - 1) > 0.5 for r, n in rates.values() if r)  # the rates do differ
    assert not [p for p in report.problems if "measured rate" in p.problem]

"""The report opens with the fusion status: a degraded trajectory is said so at the top."""

from __future__ import annotations

from pathlib import Path

from hybridnav.reports.collect import Collected
from hybridnav.reports.document import Paragraph, Table
from hybridnav.reports.fusion_status import fusion_status_section

INIT = {
    "start": "dynamic",
    "quality": {"roll_deg": 0.1, "pitch_deg": 0.6, "speed_m_s": 7.94},
    "solved": {"roll_deg": -0.1, "pitch_deg": 0.05, "speed_m_s": 7.96},
    "truth": {"roll_deg": -0.14, "pitch_deg": 0.03, "speed_m_s": 7.96},
}


def _section(fusion: dict | None):
    return fusion_status_section(Collected(out_dir=Path("."), metrics={"fusion": fusion}))


def test_degraded_trajectory_is_a_warning_with_its_reasons():
    trust = {"status": "degraded", "reasons": ["97% of 300 scan matches refused"], "signals": {}}
    section = _section({"trust": trust, "initial_state": INIT})
    warning = section.blocks[0]
    assert isinstance(warning, Paragraph) and warning.kind == "warning"
    assert "DEGRADED" in warning.text and "97% of 300 scan matches refused" in warning.text
    table = next(b for b in section.blocks if isinstance(b, Table))
    assert table.headers == ("initial state", "initialisation", "after the solve", "truth")
    assert table.rows[1] == ("pitch (°)", "0.6", "0.05", "0.03")


def test_trusted_trajectory_is_no_warning_and_no_fusion_no_section():
    section = _section({"trust": {"status": "ok", "reasons": []}, "initial_state": INIT})
    assert all(getattr(b, "kind", "text") != "warning" for b in section.blocks)
    assert _section(None) is None

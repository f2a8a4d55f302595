"""The report names the edge model the scans chose and sets the bootstrap σ beside the formal σ."""

from __future__ import annotations

from hybridnav.reports.calibration_section import _edge_and_sigma_blocks
from hybridnav.reports.document import Paragraph, Table

STAGE = {
    "edge_response": {"model": "interval", "reason": "only 13 % of 53 edges show a beam"},
    "methods": {"joint": {"edge_offset_increments": {"value": 0.5, "sigma": 0.05}}},
    "honest_sigma": {
        "method": "joint",
        "formal": {"rotation_deg": [0.1, 0.1, 0.1], "translation_mm": [1.0, 1.0, 1.0]},
        "bootstrap": {"rotation_deg": [0.1, 0.3, 0.1], "translation_mm": [1.0, 1.0, 2.0]},
        "reported": {"rotation_deg": [0.1, 0.3, 0.1], "translation_mm": [1.0, 1.0, 2.0]},
        "raised": ["rotation about y", "translation along z"],
        "disagree_ratio": 1.3,
    },
}


def test_edge_model_and_bootstrap_sigma_in_the_report():
    blocks = _edge_and_sigma_blocks(STAGE)
    text = blocks[0]
    assert isinstance(text, Paragraph)
    assert "interval" in text.text and "+0.50 ± 0.05" in text.text
    table = blocks[1]
    assert isinstance(table, Table) and table.headers[1:] == (
        "formal σ",
        "bootstrap σ",
        "reported σ",
    )
    assert ("rotation about y (°)", "0.1", "0.3", "0.3") in table.rows
    assert "translation along z" in table.caption and "disagree" in table.caption


def test_no_blocks_without_the_figures():
    assert _edge_and_sigma_blocks({}) == []

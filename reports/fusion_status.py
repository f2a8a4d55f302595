"""The report's first section for a fused dataset: can the trajectory be trusted, and how
did the estimator start (``fuse_metrics.json``'s ``trust`` and ``initial_state``)."""

from __future__ import annotations

from hybridnav.reports.collect import Collected
from hybridnav.reports.document import Block, Paragraph, Section, Table, fmt

START_WORDS = {
    "static": "at rest (standstill at the start)",
    "static_later": "from a later standstill carried back by the IMU",
    "dynamic": "in motion (laser + IMU joint solve)",
    "moving": "in motion WITHOUT an initialisation (velocity unknown, loose priors)",
    "gnss": "in motion from the GNSS/IMU alignment",
}


def fusion_status_section(c: Collected) -> Section | None:
    """Trust verdict (a warning when degraded) and the initial state against the truth."""
    fusion = c.metrics["fusion"]
    if not fusion:
        return None
    blocks: list[Block] = []
    trust = fusion.get("trust") or {}
    if trust.get("status", "ok") != "ok":
        reasons = "; ".join(trust.get("reasons") or []) or "no reason recorded"
        blocks.append(
            Paragraph(
                f"Fused trajectory {trust['status'].upper()}: not to be trusted. {reasons}.",
                "warning",
            )
        )
    elif trust:
        blocks.append(Paragraph("Fused trajectory: every check without ground truth passed."))
    init = fusion.get("initial_state") or {}
    if init.get("start"):
        q, truth = init.get("quality") or {}, init.get("truth") or {}
        solved = init.get("solved") or {}
        rows = tuple(
            (
                name,
                fmt(q.get(key), 4),
                fmt(solved.get(key), 4),
                fmt(truth.get(key), 4) if truth else "",
            )
            for name, key in (
                ("roll (°)", "roll_deg"),
                ("pitch (°)", "pitch_deg"),
                ("speed (m/s)", "speed_m_s"),
            )
        )
        blocks.append(Paragraph(f"Start: {START_WORDS.get(init['start'], init['start'])}."))
        blocks.append(Table(("initial state", "initialisation", "after the solve", "truth"), rows))
    return Section("fusion_status", "Fusion status", tuple(blocks)) if blocks else None

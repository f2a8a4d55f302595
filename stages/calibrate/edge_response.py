"""What the session's laser does at depth edges, read from its own scans; the edge model it implies.

Lasers differ where a beam's footprint straddles a plate's edge: a phase or
averaging scanner reports a *mixed* range between the plate and what lies
behind (``mixed_fraction`` reads the edge from it), a pulse scanner reporting
the first, last or strongest echo — or a thin beam — reports one surface or
the other (``interval``: the edge lies between the last beam on the plate and
the first beyond).  The view's scans are averaged, so jittered beam angles or
echoes chosen at random also show as intermediate ranges, and read correctly
as fractions.  The evidence is counted over every clear jump at the stand's
edges in the valid views (``Edge.transition_beams``): the share of edges with
at least one beam clearly between the two surfaces, and how many such beams
(the footprint's width, for the margin that keeps mixed beams out of the plate
constraints).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hybridnav.stages.calibrate.config import LaserSettings
from hybridnav.stages.calibrate.observations import View

MIXED_SHARE = 0.5
"""At least this share of edges with a beam between the surfaces: mixed returns."""
WIDE_FOOTPRINT = 1.5
"""Mixed beams per edge above which the footprint is taken as that wide (a one-increment
footprint straddles one edge with one or two beams)."""
MIN_EDGES = 6
"""Fewer measured edges than this decide nothing: the configured fallback is kept."""


@dataclass(frozen=True)
class EdgeResponse:
    """The edge model chosen for a session, and the evidence."""

    model: str
    """``mixed_fraction`` or ``interval`` (or the configured model when it is not ``auto``)."""
    edges: int
    """Clear jumps at the stand's edges examined."""
    mixed_share: float | None
    """Share of those with at least one beam between the near and far surfaces."""
    transition_beams: float | None
    """Mean number of such beams at the edges that have any (the footprint's width)."""
    footprint: float
    """Beam footprint (angle increments) the plate margins and edge σ then use."""
    reason: str
    """One sentence saying why, for the report."""

    def as_dict(self) -> dict[str, object]:
        return {
            "model": self.model,
            "edges": self.edges,
            "mixed_share": self.mixed_share,
            "transition_beams": self.transition_beams,
            "footprint_increments": self.footprint,
            "reason": self.reason,
        }


def detect_edge_response(views: list[View], settings: LaserSettings) -> EdgeResponse:
    """The edge model the session's scans call for (``settings.edge_model`` unless ``auto``)."""
    counts = [
        e.transition_beams
        for v in views
        if v.valid and v.laser is not None
        for e in v.laser.edges.values()
        if e.transition_beams is not None
    ]
    n = len(counts)
    share = float(np.mean([c > 0 for c in counts])) if n else None
    widths = [c for c in counts if c > 0]
    width = float(np.mean(widths)) if widths else None
    if settings.edge_model != "auto":
        return EdgeResponse(
            settings.edge_model, n, share, width, settings.beam_footprint,
            f"edge model {settings.edge_model} set in the configuration",
        )  # fmt: skip
    if n < MIN_EDGES or share is None:
        return EdgeResponse(
            "mixed_fraction", n, share, width, settings.beam_footprint,
            f"only {n} clear edge(s) seen: too few to tell the laser's edge response; "
            "mixed_fraction kept",
        )  # fmt: skip
    if share >= MIXED_SHARE:
        wide = width is not None and width > WIDE_FOOTPRINT
        footprint = max(settings.beam_footprint, float(width)) if wide else settings.beam_footprint
        return EdgeResponse(
            "mixed_fraction", n, share, width, footprint,
            f"{100 * share:.0f} % of {n} edges show beams between the near and far surface "
            f"({width:.1f} on average): mixed returns, read as footprint fractions",
        )  # fmt: skip
    return EdgeResponse(
        "interval", n, share, width, settings.beam_footprint,
        f"only {100 * share:.0f} % of {n} edges show a beam between the surfaces: pure "
        "returns (thin beams or echoes), each edge lies between the last plate beam and the "
        "first beyond it",
    )  # fmt: skip


def settings_for(response: EdgeResponse, settings: LaserSettings) -> LaserSettings:
    """The laser settings the second feature search uses: the chosen model and footprint."""
    return settings.model_copy(
        update={"edge_model": response.model, "beam_footprint": response.footprint}
    )

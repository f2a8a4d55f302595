"""The calibration section of the report: paper Table 1, residuals, Fig. 7, overlays."""

from __future__ import annotations

from typing import Any

import numpy as np
from hybridnav.reports import figures as fig
from hybridnav.reports.calibration import accepted_mask
from hybridnav.reports.calibration_answer import CAPTION, answer_table
from hybridnav.reports.collect import Collected
from hybridnav.reports.config import ReportConfig
from hybridnav.reports.document import Block, Gallery, Paragraph, Section, Table, fmt
from hybridnav.reports.figures import FigureWriter

OVERLAY_WIDTH_PX = 480
"""Width of the overlay thumbnails in the report (three to a row)."""


def _method_metrics(cal: dict[str, Any], method: str) -> dict[str, Any]:
    """The calibrate stage's own figures of one method (calibrate_metrics.json)."""
    return ((cal.get("stage") or {}).get("methods") or {}).get(method) or {}


def _table1(cal: dict[str, Any]) -> Table:
    rows = []
    for m in cal["methods"]:
        e = m["errors"] or {}
        s = m["sigma"] or {}
        own = _method_metrics(cal, m["method"])
        views = m["views"] or {}
        rows.append(
            (
                m["method"] + (" (chosen)" if m["chosen"] else ""),
                fmt(views.get("used")),
                fmt(own.get("dp23_mean_m"), 3),
                fmt(own.get("dpB3_mean_m"), 3),
                fmt(e.get("delta_t_percent"), 3),
                fmt(e.get("rotation_error_deg"), 3),
                fmt(e.get("translation_error_mm"), 3),
                fmt(max(s["rotation_deg"]) if s else None, 3),
                fmt(max(s["translation_mm"]) if s else None, 3),
            )
        )
    return Table(
        (
            "method",
            "views used",
            "Δp23 (m)",
            "ΔpB3 (m)",
            "δ_t (%)",
            "rotation error (°)",
            "translation error (mm)",
            "largest σ rot (°)",
            "largest σ t (mm)",
        ),
        tuple(rows),
        "In the form of paper Table 1: mean signed feature-point errors Δp23 and ΔpB3 over the "
        "views (calibrate stage, against the true feature points), then the errors of T_CL "
        "against the truth (SPEC §2) and its one-sigma uncertainty; – where not available.",
    )


def _residual_table(cal: dict[str, Any]) -> Table:
    rows = []
    for m in cal["methods"]:
        own = _method_metrics(cal, m["method"])
        ratio = own.get("error_over_sigma")
        rows.append(
            (
                m["method"],
                fmt(own.get("laser_points_detected")),
                fmt(own.get("laser_points_rejected")),
                fmt(own.get("laser_rms_m"), 3, 1000),
                fmt(own.get("reprojection_rms_px"), 3),
                fmt(max(abs(v) for v in ratio) if ratio else None, 3),
            )
        )
    return Table(
        (
            "method",
            "laser points used",
            "laser points rejected",
            "laser RMS (mm)",
            "reprojection RMS (px)",
            "largest |error| / σ",
        ),
        tuple(rows),
        "Residuals of each method; the last column compares the true error of T_CL with the "
        "method's own covariance (about 3 or less for an honest uncertainty).",
    )


def _edge_and_sigma_blocks(stage: dict[str, Any]) -> list[Block]:
    """The edge model the scans chose (with its evidence) and the formal σ beside the view
    bootstrap's spread (calibrate_metrics.json ``edge_response``, ``honest_sigma``)."""
    blocks: list[Block] = []
    edge = stage.get("edge_response")
    if edge:
        offset = _method_metrics({"stage": stage}, "joint").get("edge_offset_increments")
        text = f"Edge model: {edge['model']} — {edge['reason']}."
        if offset:
            text += (
                f" Joint estimate of how far outward the laser reads edges: "
                f"{offset['value']:+.2f} ± {offset['sigma']:.2f} beam increments."
            )
        blocks.append(Paragraph(text))
    honest = stage.get("honest_sigma")
    if honest and honest.get("bootstrap"):
        f, b, r = honest["formal"], honest["bootstrap"], honest["reported"]
        rows = []
        for key, unit in (("rotation_deg", "°"), ("translation_mm", "mm")):
            for axis, fv, bv, rv in zip("xyz", f[key], b[key], r[key], strict=True):
                name = ("rotation about " if unit == "°" else "translation along ") + axis
                rows.append((f"{name} ({unit})", fmt(fv, 3), fmt(bv, 3), fmt(rv, 3)))
        raised = honest.get("raised") or []
        why = (
            f"; raised to the bootstrap's where it exceeds the formal σ by more than "
            f"{honest['disagree_ratio']}× ({', '.join(raised)}): the views disagree more "
            "than the noise model says"
            if raised
            else "; the two agree, the formal σ is reported"
        )
        blocks.append(
            Table(
                ("component", "formal σ", "bootstrap σ", "reported σ"),
                tuple(rows),
                f"One-sigma of {honest['method']}'s T_CL: its covariance, the robust spread "
                f"over resamples of the views (1.4826·MAD){why}.",
            )
        )
    return blocks


def calibration_section(c: Collected, fw: FigureWriter, config: ReportConfig) -> Section | None:
    cal = c.metrics["calibration"]
    if cal is None:
        return None
    blocks: list[Block] = []
    if c.estimates:
        answer = answer_table(c.estimates)
        blocks.append(Table(answer.header, answer.rows, CAPTION))
    blocks.append(Paragraph(f"Calibration outputs read from {cal['source']}."))
    if cal["methods"]:
        blocks.append(_table1(cal))
        blocks.append(_residual_table(cal))
        chosen = cal["methods"][0]
        if chosen["sigma"] is not None:
            s = chosen["sigma"]
            blocks.append(
                Table(
                    ("axis", "σ rotation (°)", "σ translation (mm)"),
                    tuple(
                        (a, fmt(r, 3), fmt(t, 3))
                        for a, r, t in zip(
                            "xyz", s["rotation_deg"], s["translation_mm"], strict=True
                        )
                    ),
                    f"One-sigma uncertainty of the chosen estimate ({chosen['method']}), from its "
                    "covariance (tangent of T_CL: rotation, then translation, laser frame).",
                )
            )
        blocks += _edge_and_sigma_blocks(cal.get("stage") or {})
        for m in cal["methods"]:
            own = _method_metrics(cal, m["method"]).get("warnings") or []
            warnings = dict.fromkeys([*m["warnings"], *own])  # each once, in order
            blocks += [Paragraph(f"{m['method']}: {w}", "warning") for w in warnings]
    views = c.views
    if views is not None and "accepted" in views:
        blocks += _views_blocks(c, fw, cal, views)
    if c.calibration_dir is not None:
        overlays = _accepted_first(sorted((c.calibration_dir / "overlays").glob("*.png")), views)[
            : config.overlays
        ]
        if overlays:
            blocks.append(
                Gallery(
                    tuple(
                        fw.thumbnail(
                            png,
                            f"overlay_{png.stem}",
                            f"{_view_label(png.stem, views)}: laser points on the image "
                            "through T_CL",
                            OVERLAY_WIDTH_PX,
                        )
                        for png in overlays
                    )
                )
            )
    return Section("calibration", "Calibration", tuple(blocks))


def _views_blocks(c: Collected, fw: FigureWriter, cal: dict[str, Any], views: Any) -> list[Block]:
    ok = accepted_mask(views)
    summary = cal.get("views") or {}
    reasons = ", ".join(f"{k}: {v}" for k, v in (summary.get("reasons") or {}).items())
    blocks: list[Block] = [
        Paragraph(
            f"{summary.get('accepted')} of {summary.get('total')} views accepted"
            + (f"; rejected for: {reasons}." if reasons else ".")
        )
    ]
    t_col = views.columns[0]
    t_s = (views[t_col].to_numpy(np.int64) - int(views[t_col].iloc[0])) * 1e-9
    p_cols = [f"{p}_{a} [m]" for p in ("p2", "p3", "p4") for a in ("x", "y")]
    p_L = views[p_cols].to_numpy(float).reshape(-1, 3, 2) if set(p_cols) <= set(views) else None
    if p_L is not None and np.isfinite(p_L).any():  # a chessboard has no p2..p4: no Fig. 7
        shares = {
            m["method"]: float(np.mean(accepted_mask(views, f"accepted_{m['method']}")))
            for m in cal["methods"]
            if f"accepted_{m['method']}" in views
        }
        blocks.append(
            fw.add(
                "calibration_views",
                lambda: fig.view_diagram(p_L, ok, shares),
                "Laser feature points p2, p3, p4 of every view in the scan plane, "
                "accepted as dots and rejected as crosses; the bars give each "
                "method's share of accepted views (after paper Fig. 7).",
            )
        )
    groups: dict[str, dict[str, np.ndarray]] = {}
    for col in views.columns:
        unit = _residual_unit(str(col))
        if unit is not None and np.isfinite(views[col].to_numpy(float)).any():
            groups.setdefault(unit, {})[str(col)] = views[col].to_numpy(float)
    for unit, series in groups.items():
        blocks.append(
            fw.add(
                f"calibration_residuals_{unit}",
                lambda series=series, unit=unit: fig.view_residuals(t_s, series, ok, unit),
                f"Per-view residuals of the calibration in {RESIDUAL_UNITS[unit]}.",
            )
        )
    return blocks


RESIDUAL_UNITS = {"px": "pixels", "m": "metres", "whitened": "whitened units (σ)"}
"""Each residual plot holds one unit (``results.ViewOutcome.residual``): paper and hoang
in pixels, joint a whitened RMS, checkerboard metres; the target fits are pixels."""
_METHOD_UNITS = {"paper": "px", "hoang": "px", "joint": "whitened", "checkerboard": "m"}


def _residual_unit(column: str) -> str | None:
    """The unit of a residual column of ``calibration_views.csv``, ``None`` for others."""
    if column.startswith("residual_"):
        return _METHOD_UNITS.get(column.removeprefix("residual_"))
    if "rms" in column and "[px]" in column:
        return "px"
    return None


def _accepted_first(overlays: list[Any], views: Any) -> list[Any]:
    """Overlays of accepted views first (in time order), then the rejected ones: the
    gallery shows a handful, and a user wants to see the views the estimate rests on."""
    if views is None or "accepted" not in views:
        return overlays
    accepted = {
        str(t) for t, ok in zip(views[views.columns[0]], accepted_mask(views), strict=True) if ok
    }
    return sorted(overlays, key=lambda png: png.stem not in accepted)


def _view_label(stem: str, views: Any) -> str:
    """``view 3 at 20.0 s (accepted)`` rather than a raw nanosecond stamp."""
    if views is None or "accepted" not in views or not stem.isdigit():
        return f"view {stem}"
    stamps = views[views.columns[0]].to_numpy(np.int64)
    hit = np.flatnonzero(stamps == int(stem))
    if not hit.size:
        return f"view {stem}"
    k = int(hit[0])
    status = "accepted" if accepted_mask(views)[k] else f"rejected: {views['reason'].iloc[k]}"
    return f"view {k + 1} at {(stamps[k] - stamps[0]) * 1e-9:.1f} s ({status})"

"""The report's sections, built from the collected outputs; figures are drawn on the way.

Each ``*_section`` function returns a ``Section`` or ``None`` when the run has
nothing for it (no calibration, no trajectory, no map), so a report never shows
an empty heading.  Figures are written to ``figures/`` beside the report.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hybridnav.reports import figures as fig
from hybridnav.reports.calibration_section import calibration_section
from hybridnav.reports.collect import Collected
from hybridnav.reports.config import ReportConfig
from hybridnav.reports.document import (
    Block,
    Paragraph,
    Section,
    Table,
    fmt,
    key_value_table,
)
from hybridnav.reports.figures import FigureWriter
from hybridnav.reports.fusion_status import fusion_status_section
from hybridnav.stages.fuse.metrics import read_covariances

FUSION_NOT_SHOWN = ("evaluation", "notes", "initial_state", "trust")
"""fuse_metrics.json keys left out of the report's table (shown elsewhere, or long text)."""


def health_section(c: Collected, fw: FigureWriter) -> Section | None:
    inspect = c.metrics["inspect"]
    if inspect is None:
        return None
    rows = []
    for s in inspect["sensors"]:
        extra = ""
        if s.get("return_fraction") is not None:
            extra = f"returns {fmt(100 * s['return_fraction'], 3)} %"
        elif s.get("image_size"):
            extra = "×".join(str(v) for v in s["image_size"]) + f" {s.get('image_type') or ''}"
        rows.append(
            (
                s["name"],
                s["kind"],
                fmt(s["records"]),
                fmt(s.get("rate_hz"), 4),
                fmt(s.get("nominal_rate_hz"), 4),
                fmt(s.get("duration_s"), 4),
                fmt(s.get("largest_gap_s"), 3),
                fmt(s.get("gaps")),
                fmt(s.get("skipped")),
                extra,
            )
        )
    blocks: list[Block] = [
        Paragraph(
            f"{inspect['dataset']} ({inspect['kind']}, {inspect['source_format']}): "
            f"{fmt(inspect.get('duration_s'), 4)} s of data, {inspect['skipped']} records "
            f"skipped, ground truth: {', '.join(inspect.get('ground_truth') or []) or 'none'}."
        ),
        Table(
            (
                "sensor",
                "kind",
                "records",
                "rate (Hz)",
                "configured (Hz)",
                "span (s)",
                "largest gap (s)",
                "gaps",
                "skipped",
                "notes",
            ),
            tuple(rows),
        ),
    ]
    for p in inspect["problems"][:20]:
        where = p["path"] if p.get("record") is None else f"{p['path']}: {p['record']}"
        blocks.append(Paragraph(f"{p['severity']}: {where}: {p['problem']}", "warning"))
    if len(inspect["problems"]) > 20:
        blocks.append(Paragraph(f"… and {len(inspect['problems']) - 20} more (inspect.json)."))
    if inspect["sensors"]:
        blocks.append(
            fw.add(
                "sensor_rates",
                lambda: fig.sensor_rates(inspect["sensors"]),
                "Measured against configured rates, and the largest gap per sensor.",
            )
        )
    return Section("health", "Dataset health", tuple(blocks))


def trajectory_section(c: Collected, fw: FigureWriter) -> Section | None:
    traj = c.metrics["trajectory"]
    if traj is None:
        return None
    blocks: list[Block] = []
    segments: list[str] = []
    if c.evals:
        segments = list(c.evals[0].summary["rpe_m"])
        rows = []
        for e in c.evals:
            s = e.summary
            rpe = [fmt((s["rpe_m"][k] or {}).get("rmse"), 3) for k in segments]
            rows.append(
                (
                    fig.LABELS[e.name],
                    fmt(s["poses"]),
                    fmt(s["distance_m"], 4),
                    fmt(s["ate_se3"]["rmse"], 3),
                    fmt(s["ate_se3_percent"], 3),
                    fmt(s["ate_unaligned"]["rmse"], 3),
                    *rpe,
                    fmt(s["drift_percent"], 3),
                    fmt(s["final_error_m"], 3),
                )
            )
        blocks.append(
            Table(
                (
                    "estimate",
                    "poses",
                    "length (m)",
                    "ATE aligned (m)",
                    "ATE (% of length)",
                    "ATE not aligned (m)",
                    *[f"RPE {k} m (m)" for k in segments],
                    "drift (%)",
                    "final error (m)",
                ),
                tuple(rows),
                "evo: the truth interpolated at each pose's time; ATE = RMSE of the position "
                "error after "
                "SE(3) Umeyama alignment (and without); RPE = RMSE of the translation part over "
                "consecutive segments of that length; drift = final error / length.",
            )
        )
    else:
        blocks.append(Paragraph("No ground truth: trajectory accuracy cannot be measured."))
        if c.paths:
            blocks.append(_no_truth_table(c))
    if c.paths:
        shown = " and ".join(
            {"gt": "the truth", "fused": "the fused", "imu_only": "the IMU-only"}[n]
            for n in ("gt", "fused", "imu_only")
            if n in c.paths
        )
        blocks.append(
            fw.add(
                "trajectory_top",
                lambda: fig.trajectory_top(c.paths),
                f"Top view of {shown} trajectories.",
            )
        )
    if c.evals:
        blocks.append(
            fw.add(
                "position_error", lambda: fig.error_over_time(c.evals), "Position error over time."
            )
        )
        blocks.append(
            fw.add(
                "rotation_error",
                lambda: fig.rotation_over_time(c.evals),
                "Rotation error over time, in the truth's frame (heading gauge-aligned).",
            )
        )
    cons = c.consistency
    if cons is not None:
        blocks.append(
            fw.add(
                "error_envelope",
                lambda: fig.error_envelope(cons),
                "Fused position error along the body axes with the 3σ envelope "
                "of the marginal covariance (trajectory_fused_cov.csv).",
            )
        )
    if c.evals and segments:
        blocks.append(fw.add("rpe", lambda: fig.rpe_bars(c.evals), "RPE per segment length."))
    if cons is not None:
        s = cons.summary
        blocks.append(
            Paragraph(
                f"NEES (6 DoF) over {s['evaluated']} keyframes: mean {fmt(s['mean'], 3)} "
                f"(6 expected); {fmt(100 * s['fraction_inside_95'], 3)} % below the 95 % bound "
                f"{fmt(s['bound_95'], 4)}, "
                f"{fmt(100 * s['fraction_in_two_sided_95'], 3)} % inside the two-sided 95 % "
                "interval; position NEES mean "
                f"{fmt(s['position_mean'], 3)} (3 expected)."
            )
        )
        blocks.append(fw.add("nees", lambda: fig.nees_plot(cons), "NEES of the fused keyframes."))
    fusion = c.metrics["fusion"]
    if fusion:
        shown = {k: v for k, v in fusion.items() if k not in FUSION_NOT_SHOWN}
        blocks.append(
            key_value_table(
                shown,
                "fuse_metrics.json (its own evaluation is in "
                "metrics.json; the table above is the report's)",
            )
        )
    return Section("trajectory", "Trajectory", tuple(blocks))


def _no_truth_table(c: Collected) -> Table:
    """Without a truth: what can still be said, the path length and the fused estimate's
    own one-sigma position uncertainty at its last keyframe."""
    sigma = None
    cov_path = c.out_dir / "trajectory_fused_cov.csv"
    if cov_path.is_file():
        _, cov = read_covariances(cov_path)
        if len(cov) and np.all(np.isfinite(cov[-1, 3:, 3:])):
            sigma = float(np.sqrt(np.trace(cov[-1, 3:, 3:])))
    rows = []
    for name in ("fused", "imu_only"):
        if name in c.paths:
            length = float(np.linalg.norm(np.diff(c.paths[name], axis=0), axis=1).sum())
            rows.append((name, fmt(length, 4), fmt(sigma, 3) if name == "fused" else "–"))
    return Table(
        ("trajectory", "path length (m)", "final position σ (m)"),
        tuple(rows),
        "Path length of each estimate; σ = sqrt(trace) of the fused estimate's position "
        "covariance at its last keyframe (– when the covariances were not computed).",
    )


def map_section(c: Collected, fw: FigureWriter) -> Section | None:
    m = c.metrics["map"]
    if m is None:
        return None
    d = m.get("distance_to_world") or {}
    rows = [
        ("points", fmt(m["points"])),
        (
            "coloured by the camera",
            f"{fmt(m['colored_points'])} ({fmt(100 * (m['colored_fraction'] or 0), 3)} %)",
        ),
        ("voxel size (mm)", fmt(m["voxel_size_m"], 3, 1000)),
        ("trajectory", str(m["trajectory"])),
        ("mean distance to world.ply (mm)", fmt(d.get("mean_m"), 3, 1000)),
        ("95th percentile (mm)", fmt(d.get("p95_m"), 3, 1000)),
        ("mean / laser range σ", fmt(d.get("mean_over_range_sigma"), 3)),
    ]
    a = m.get("distance_to_world_aligned") or {}
    if a:
        rows += [
            ("mean distance after SE(3) alignment (mm)", fmt(a.get("mean_m"), 3, 1000)),
            ("95th percentile after alignment (mm)", fmt(a.get("p95_m"), 3, 1000)),
        ]
    blocks: list[Block] = [Table(("figure", "value"), tuple(rows), "map_metrics.json")]
    cloud = c.cloud
    if cloud is not None and len(cloud.points_W):
        blocks.append(
            fw.add(
                "map_top",
                lambda: fig.map_topdown(cloud.points_W, cloud.rgb, cloud.colored, 400_000),
                "Top-down view of map.ply.",
            )
        )
    if d:
        hist, mean, p95 = d["histogram"], d["mean_m"], d["p95_m"]
        blocks.append(
            fw.add(
                "map_distances",
                lambda: fig.distance_histogram(hist, mean, p95),
                "Distances from the map points to the true surfaces.",
            )
        )
    return Section("map", "Map", tuple(blocks))


def cost_section(c: Collected, fw: FigureWriter) -> Section | None:
    """The stages' cost as a figure; the numbers are in ``cost.csv``, not in the text, so that
    ``report.md`` is the same for two runs of the same inputs."""
    cost = c.cost
    if not cost:
        return None
    text = Paragraph(
        "Wall time, CPU time, peak memory and time over real time of every stage before the "
        "report are in cost.csv (timings differ from run to run, so they stay out of this "
        "text and metrics.json)."
    )
    figure = fw.add("cost", lambda: fig.cost_bars(cost), "Cost per stage.")
    return Section("cost", "Cost", (text, figure))


def notes_section(c: Collected) -> Section | None:
    if not c.notes:
        return None
    blocks = tuple(
        Paragraph(f"{stage}: {note}") for stage, notes in c.notes.items() for note in notes
    )
    return Section("notes", "Stage notes", blocks)


def build_sections(c: Collected, root: Path, config: ReportConfig) -> tuple[Section, ...]:
    """Every section that has content, in report order."""
    fw = FigureWriter(root, config.figure_dpi, config.figure_workers)
    found = (
        fusion_status_section(c),
        health_section(c, fw),
        calibration_section(c, fw, config),
        trajectory_section(c, fw),
        map_section(c, fw),
        cost_section(c, fw),
        notes_section(c),
    )
    fw.close()
    return tuple(s for s in found if s is not None)

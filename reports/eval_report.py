"""The files of ``hybridnav eval``: ``eval.json``, ``eval.md``, ``eval.html`` and their plots.

A small report in the same document model as the run report (``reports.document``,
rendered by ``reports.html`` and ``reports.markdown``): the statistics table, the
trajectories seen from above, and the translation and rotation errors along the
trajectory.  The numbers come from ``reports.eval_trajectories`` only.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.datasets.atomic import write_text
from hybridnav.reports import html, markdown
from hybridnav.reports.document import Document, Paragraph, Section, Table
from hybridnav.reports.eval_trajectories import EvalResult, EvalSettings
from hybridnav.reports.figures import COLORS, FigureWriter
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

EVAL_FILES = ("eval.json", "eval.md", "eval.html")
STAT_KEYS = ("rmse", "mean", "median", "std", "min", "max")
DPI = 110


def _figure(width: float, height: float, **kw: Any) -> tuple[Figure, Any]:
    """A figure on an Agg canvas (no pyplot state), as ``reports.figures`` draws them."""
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(**kw)


def _paths(res: EvalResult) -> Figure:
    fig, ax = _figure(6.0, 5.0)
    a, b = sorted(np.argsort(np.ptp(res.ref_xyz, axis=0))[-2:])  # KITTI drives in x-z
    ax.plot(res.ref_xyz[:, a], res.ref_xyz[:, b], color=COLORS["gt"], label="reference")
    ax.plot(res.est_xyz[:, a], res.est_xyz[:, b], color=COLORS["fused"], label="estimate")
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel(f"{'xyz'[a]} (m)")
    ax.set_ylabel(f"{'xyz'[b]} (m)")
    ax.legend(fontsize=8)
    return fig


def _errors(res: EvalResult) -> Figure:
    fig, (ax1, ax2) = _figure(7.5, 4.6, nrows=2, sharex=True)
    x = res.stamps_s if res.stamps_s is not None else np.arange(res.pairs)
    ax1.plot(x, res.ate_errors_m, color=COLORS["fused"])
    ax1.set_ylabel("position error (m)")
    ax2.plot(x, res.ate_rot_errors_deg, color=COLORS["imu_only"])
    ax2.set_ylabel("rotation error (°)")
    ax2.set_xlabel("time since the first pair (s)" if res.stamps_s is not None else "pose index")
    return fig


def _stats_table(res: EvalResult, settings: EvalSettings) -> Table:
    unit = "frames" if settings.delta_unit.value == "f" else "m"
    rows = (
        ("ATE translation (m)", res.ate_m),
        ("ATE rotation (°)", res.ate_rot_deg),
        (f"RPE translation (m) over {settings.delta:g} {unit}", res.rpe_m),
        (f"RPE rotation (°) over {settings.delta:g} {unit}", res.rpe_rot_deg),
    )
    return Table(
        ("metric", *STAT_KEYS),
        tuple((name, *(f"{s[k]:.6f}" for k in STAT_KEYS)) for name, s in rows),
        "evo's APE and RPE (translation part, rotation angle) on the paired poses.",
    )


def write_eval(out: Path, ref: Path, est: Path, res: EvalResult, settings: EvalSettings) -> None:
    """Write ``EVAL_FILES`` and ``figures/`` into ``out`` (created)."""
    out.mkdir(parents=True, exist_ok=True)
    doc_json = res.document(ref, est, settings)
    write_text(out / "eval.json", json.dumps(doc_json, indent=2) + "\n")
    fw = FigureWriter(out, DPI)
    how = f"paired by {res.pairing}" + (", SE(3)-aligned" if settings.align else ", not aligned")
    section = Section(
        "eval",
        "Trajectory error",
        (
            Paragraph(
                f"{est} ({res.formats[1].value}) against {ref} ({res.formats[0].value}): "
                f"{res.pairs} pose pairs, {how}."
            ),
            _stats_table(res, settings),
            fw.add(
                "eval_paths",
                lambda: _paths(res),
                "Reference and estimate on the two axes they extend most along.",
            ),
            fw.add(
                "eval_errors",
                lambda: _errors(res),
                "Position and rotation error of every pair (APE).",
            ),
        ),
    )
    fw.close()  # every figure drawn (in child processes) before the pages embed them
    doc = Document(
        title=f"hybridnav eval: {est.name}",
        subtitle=f"reference {ref.name}",
        sections=(section,),
        files=(("eval.json", "eval.json"), ("eval.md", "eval.md")),
    )
    write_text(out / "eval.md", markdown.render(doc))
    write_text(out / "eval.html", html.render(doc, out))

"""The report stage: ``report.html``, ``report.md``, ``metrics.json``, CSVs, ``recording.rrd``.

It reads the outputs of the stages that ran before it (never recomputing them),
evaluates them (``reports.collect``), draws the figures and writes the two
renderings of one document, the CSV series and the rerun recording.  It applies
to both dataset kinds; sections without content are left out.
"""

from __future__ import annotations

from hybridnav.datasets.errors import StageError
from hybridnav.reports import html, markdown
from hybridnav.reports.collect import collect
from hybridnav.reports.config import ReportConfig
from hybridnav.reports.document import Document
from hybridnav.reports.metrics import dumps
from hybridnav.reports.sections import build_sections
from hybridnav.reports.tables import write_tables
from hybridnav.stages.contract import Stage, StageContext

RECORDING = "recording.rrd"


def run(ctx: StageContext) -> None:
    """Build every report file of one dataset into ``ctx.work_dir``."""
    config = ctx.config
    if not isinstance(config, ReportConfig):
        raise StageError(f"report stage given a {type(config).__name__}, not a ReportConfig")
    ds = ctx.dataset
    c = collect(ctx.out_dir, ds, ctx.calibration, config, ctx.earlier)
    out = ctx.work_dir
    sections = build_sections(c, out, config)
    files = [("metrics.json", "metrics.json"), ("report.md", "report.md")]
    files += [(name, name) for name in write_tables(c, out)]
    if config.rerun:
        from hybridnav.reports.rerun_log import write_recording

        write_recording(ds, c, out / RECORDING, config, ctx.progress)
        files.append(("rerun recording", RECORDING))
    doc = Document(
        title=f"hybridnav report: {ds.name}",
        subtitle=f"{ds.info.kind} session, {len(ds.sensors)} sensors ({', '.join(ds.sensors)})",
        sections=sections,
        files=tuple(files),
    )
    (out / "metrics.json").write_text(dumps(c.metrics), encoding="utf-8")
    (out / "report.md").write_text(markdown.render(doc), encoding="utf-8")
    (out / "report.html").write_text(html.render(doc, out), encoding="utf-8")


STAGE = Stage(
    name="report",
    kinds=("calibration", "navigation"),
    needs=("ingest", "calibrate", "fuse", "map"),
    outputs=("report.html", "report.md", "metrics.json"),
    run=run,
    config_model=ReportConfig,
)

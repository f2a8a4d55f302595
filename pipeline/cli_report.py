"""``hybridnav report OUT``: rebuild the reports of a run from its stage outputs."""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console


def register(app: typer.Typer) -> None:
    """Add ``report`` to ``app``."""
    app.command("report")(report)


def report(
    out: Annotated[Path, typer.Argument(help="The OUT folder of a hybridnav run.")],
) -> None:
    """Rebuild report.html, report.md, metrics.json, the CSVs and recording.rrd of every
    dataset in OUT from its stage outputs, without recomputing any stage."""
    from hybridnav.pipeline.rebuild import dataset_folders, rebuild

    console = Console()
    for folder in dataset_folders(out):
        rebuild(folder)
        console.print(f"{folder.name}: {folder / 'report.html'}", markup=False, soft_wrap=True)

"""``hybridnav calibrate DATASET --out OUT [--method ...] [--config FILE]``.

The ingest and calibrate stages of the pipeline, through the same runner as
``hybridnav run`` (cached, atomic, with manifests).  ``--method`` overrides
``calibrate.method`` of the config file; the effective config, saved as
``OUT/<dataset>/config.yaml``, shows the method that ran.
"""

from __future__ import annotations

import tempfile
from enum import StrEnum
from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console


class MethodChoice(StrEnum):
    """Values of ``--method``."""

    paper = "paper"
    hoang = "hoang"
    checkerboard = "checkerboard"
    joint = "joint"
    all = "all"


def calibrate(
    dataset: Annotated[Path, typer.Argument(metavar="DATASET", help="Calibration session.")],
    out: Annotated[Path, typer.Option("--out", help="OUT folder; writes OUT/<dataset name>/.")],
    method: Annotated[
        MethodChoice | None,
        typer.Option("--method", help="Method (default: the config's, else all that apply)."),
    ] = None,
    config: Annotated[
        Path | None, typer.Option("--config", help="Run config, YAML or TOML (calibrate: ...).")
    ] = None,
) -> None:
    """Calibrate the laser→camera extrinsic T_CL on a stand session (SPEC section 6 outputs)."""
    import yaml
    from hybridnav.pipeline.batch import prepare_jobs
    from hybridnav.pipeline.cli_run import batch_exit_code, execute
    from hybridnav.pipeline.config import read_config_file

    if method is None:
        results = execute([dataset], out, config=config, stages=["calibrate"], console=Console())
    else:
        # Validate the user's file as given (errors name it), then run with the override.
        prepare_jobs([dataset], out, config=config, stages=["calibrate"])
        raw = read_config_file(config) if config is not None else {}
        section = dict(raw.get("calibrate") or {})
        raw = {**raw, "calibrate": {**section, "method": method.value}}
        with tempfile.TemporaryDirectory(prefix="hybridnav-calibrate-") as tmp:
            effective = Path(tmp) / "config.yaml"
            effective.write_text(yaml.safe_dump(raw, sort_keys=False), encoding="utf-8")
            results = execute(
                [dataset], out, config=effective, stages=["calibrate"], console=Console()
            )
    for r in results:
        if r.ok and r.out_dir is not None:
            _print_summary(Path(r.out_dir), Console())
    raise typer.Exit(batch_exit_code(results, own_codes=True))


def _print_summary(folder: Path, console: Console) -> None:
    """Per method: views used, 1-sigma, and the errors when the dataset has the truth."""
    import json

    from rich.table import Table

    path = folder / "calibrate_metrics.json"
    if not path.is_file():
        return
    metrics = json.loads(path.read_text(encoding="utf-8"))
    table = Table(title=f"T_CL of {folder.name} (calibration.yaml = {metrics['chosen']})")
    for col in ("method", "views", "σ rot (deg)", "σ trans (mm)", "rot err (deg)", "δ_t (%)"):
        table.add_column(col, justify="left" if col == "method" else "right")
    for method, m in metrics["methods"].items():
        rot = m.get("rotation_error_deg")
        dt = m.get("delta_t_percent")
        table.add_row(
            method,
            f"{m['views_used']}/{m['views_used'] + m['views_rejected']}",
            " ".join(f"{x:.3f}" for x in m["sigma"]["rotation_deg"]),
            " ".join(f"{x:.1f}" for x in m["sigma"]["translation_mm"]),
            "" if rot is None else f"{rot:.3f}",
            "" if dt is None else f"{dt:.2f}",
        )
    console.print(table)
    for method, m in metrics["methods"].items():
        for w in m["warnings"]:
            console.print(f"{method}: {w}", markup=False)
    for method, why in metrics["failures"].items():
        console.print(f"{method} failed: {why}", markup=False)


def register(app: typer.Typer) -> None:
    """Add ``calibrate`` to ``app``."""
    app.command("calibrate")(calibrate)

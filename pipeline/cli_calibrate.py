"""``hybridnav calibrate DATASET --out OUT [--method ...] [--config FILE]``.

The ingest and calibrate stages of the pipeline, through the same runner as
``hybridnav run`` (cached, atomic, with manifests).  ``--method`` overrides
``calibrate.method`` of the config file; the effective config, saved as
``OUT/<dataset>/config.yaml``, shows the method that ran.  The report stage runs
too unless ``--no-report`` (a calibration is read in its report), and the
console shows the answer itself: ``T_CL`` per method (``reports.calibration_answer``).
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
    report: Annotated[
        bool, typer.Option("--report/--no-report", help="Also write report.html/report.md.")
    ] = True,
) -> None:
    """Calibrate the laser→camera extrinsic T_CL on a stand session (SPEC section 6 outputs)."""
    import yaml
    from hybridnav.pipeline.batch import prepare_jobs
    from hybridnav.pipeline.cli_run import batch_exit_code, execute
    from hybridnav.pipeline.config import read_config_file

    def run(stages: list[str]) -> list:
        if method is None:
            return execute([dataset], out, config=config, stages=stages, console=Console())
        # Validate the user's file as given (errors name it), then run with the override.
        prepare_jobs([dataset], out, config=config, stages=stages)
        raw = read_config_file(config) if config is not None else {}
        section = dict(raw.get("calibrate") or {})
        raw = {**raw, "calibrate": {**section, "method": method.value}}
        with tempfile.TemporaryDirectory(prefix="hybridnav-calibrate-") as tmp:
            effective = Path(tmp) / "config.yaml"
            effective.write_text(yaml.safe_dump(raw, sort_keys=False), encoding="utf-8")
            return execute([dataset], out, config=effective, stages=stages, console=Console())

    # The report only after a calibration ran: on a session of another kind nothing runs
    # and the exit code says why (2), instead of a report of nothing.
    results = run(["calibrate"])
    calibrated = all(r.ok and "calibrate" not in r.not_applicable for r in results)
    if report and calibrated:
        results = run(["calibrate", "report"])
    for r in results:
        if r.ok and r.out_dir is not None and "calibrate" not in r.not_applicable:
            _print_summary(Path(r.out_dir), Console())
    raise typer.Exit(batch_exit_code(results, own_codes=True))


def _print_summary(folder: Path, console: Console) -> None:
    """Per method: T_CL with σ, views and residuals; then the errors when there is a truth."""
    import json

    from hybridnav.reports.calibration import read_estimates
    from hybridnav.reports.calibration_answer import answer_table
    from rich.table import Table

    path = folder / "calibrate_metrics.json"
    if not path.is_file():
        return
    metrics = json.loads(path.read_text(encoding="utf-8"))
    table = answer_table(read_estimates(folder))
    answer = Table(title=f"T_CL of {folder.name} (calibration.yaml = {metrics['chosen']})")
    for k, col in enumerate(table.header):
        answer.add_column(col, justify="left" if k == 0 else "right")
    for row in table.rows:
        answer.add_row(*row)
    console.print(answer)
    if metrics.get("has_truth"):
        errors = Table(title="against the session's true T_CL")
        for col in ("method", "rot err (deg)", "δ_t (%)"):
            errors.add_column(col, justify="left" if col == "method" else "right")
        for method, m in metrics["methods"].items():
            rot, dt = m.get("rotation_error_deg"), m.get("delta_t_percent")
            errors.add_row(
                method,
                "" if rot is None else f"{rot:.3f}",
                "" if dt is None else f"{dt:.2f}",
            )
        console.print(errors)
    for method, m in metrics["methods"].items():
        for w in m["warnings"]:
            console.print(f"{method}: {w}", markup=False)
    for method, why in metrics["failures"].items():
        console.print(f"{method} failed: {why}", markup=False)
    console.print(f"outputs in {folder}", markup=False)


def register(app: typer.Typer) -> None:
    """Add ``calibrate`` to ``app``."""
    app.command("calibrate")(calibrate)

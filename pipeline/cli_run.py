"""``hybridnav run DATASET... --out OUT``: every dataset as one job through an executor.

Heavy imports (the runner, the stages, dask) happen inside the functions so
that ``hybridnav --help`` stays instant.  ``execute`` is the same run with
progress bars and the summary table, for other commands (``demo``) to call.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from enum import StrEnum
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console

if TYPE_CHECKING:
    from hybridnav.pipeline.runner import JobResult


class ExecutorKind(StrEnum):
    """Values of ``--executor``."""

    local = "local"
    dask = "dask"


def execute(
    datasets: Sequence[Path],
    out: Path,
    *,
    config: Path | None = None,
    stages: Sequence[str] | None = None,
    calibration: Path | None = None,
    executor: str = "local",
    scheduler: str | None = None,
    workers: int | None = None,
    console: Console | None = None,
    registry: Mapping[str, str] | None = None,
    opener: str | None = None,
) -> list[JobResult]:
    """Run a batch showing rich progress (stderr) and then the summary table (``console``).

    The arguments are those of ``hybridnav run`` (see ``pipeline.batch.prepare_jobs``);
    ``registry`` and ``opener`` replace the pipeline's stages (tests, other pipelines).

    Raises:
        ConfigError: an option shared by all jobs is wrong (nothing has run).
    """
    from hybridnav.pipeline.batch import prepare_jobs, run_batch
    from hybridnav.pipeline.cli_display import BatchProgress, summary_table
    from hybridnav.pipeline.executors import make_executor
    from hybridnav.pipeline.registry import STAGES
    from hybridnav.pipeline.runner import DEFAULT_OPENER

    console = console or Console()
    progress_console = Console(stderr=True)
    with progress_console.status("checking options, loading the stages"):
        specs = prepare_jobs(
            datasets,
            out,
            config=config,
            stages=stages,
            calibration=calibration,
            registry=registry if registry is not None else STAGES,
            opener=opener or DEFAULT_OPENER,
        )
    runner = make_executor(executor, scheduler, workers)
    with BatchProgress([s.dataset for s in specs], progress_console) as bars:
        results = run_batch(specs, runner, bars.handle, bars.finished)
    console.print(summary_table(results))
    for r in results:
        if r.traceback:
            console.print(f"\ntraceback of {r.dataset}:\n{r.traceback}", markup=False)
    return results


def run(
    datasets: Annotated[
        list[Path],
        typer.Argument(metavar="DATASET", help="Dataset folders or bags; each one is a job."),
    ],
    out: Annotated[Path, typer.Option("--out", help="OUT folder; dataset NAME writes OUT/NAME/.")],
    config: Annotated[
        Path | None, typer.Option("--config", help="Run config, YAML or TOML (see README).")
    ] = None,
    stages: Annotated[
        str | None,
        typer.Option("--stages", help="Comma-separated stages to run; their needs are added."),
    ] = None,
    calibration: Annotated[
        Path | None,
        typer.Option("--calibration", help="calibration.yaml whose T_CL the fuse stage uses."),
    ] = None,
    executor: Annotated[
        ExecutorKind, typer.Option("--executor", help="Where jobs run.")
    ] = ExecutorKind.local,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="dask scheduler address (implies --executor dask)."),
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option("--workers", min=1, help="Jobs at once (local) or LocalCluster workers."),
    ] = None,
) -> None:
    """Run the pipeline's stages on every DATASET, reusing cached outputs."""
    selected = [s.strip() for s in stages.split(",") if s.strip()] if stages else None
    results = execute(
        datasets,
        out,
        config=config,
        stages=selected,
        calibration=calibration,
        executor=executor.value,
        scheduler=scheduler,
        workers=workers,
    )
    code = exit_code(results)
    if code:
        raise typer.Exit(code)


DEGRADED_EXIT_CODE = 6
"""``run``'s exit code when every job completed but a result is ``degraded`` (decision 21):
a result the tool cannot trust is never a plain success (SPEC section 5)."""


def exit_code(results: Sequence[JobResult]) -> int:
    """1 when a job failed, else ``DEGRADED_EXIT_CODE`` when a result is degraded, else 0."""
    if not all(r.ok for r in results):
        return 1
    return DEGRADED_EXIT_CODE if any(r.status == "degraded" for r in results) else 0


def register(app: typer.Typer) -> None:
    """Add ``run`` to ``app``."""
    app.command("run")(run)

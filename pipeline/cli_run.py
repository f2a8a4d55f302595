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
        if r.out_dir is not None:
            console.print(f"{r.name or r.dataset}: outputs in {r.out_dir}", markup=False)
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
    trajectory_format: Annotated[
        str,
        typer.Option("--trajectory-format", help="Also write trajectory_*.tum as kitti or euroc."),
    ] = "tum",
) -> None:
    """Run the pipeline's stages on every DATASET, reusing cached outputs."""
    from hybridnav.datasets.errors import ConfigError
    from hybridnav.datasets.trajectory_formats import OutputFormat

    if trajectory_format not in OutputFormat.__members__:
        raise ConfigError(
            "--trajectory-format", f"{trajectory_format!r} is not tum, kitti or euroc"
        )
    if not any(Path(d).exists() for d in datasets):  # say so before loading the stages
        from hybridnav.datasets.errors import DatasetError

        raise DatasetError(datasets[0], "dataset not found")
    selected = parse_stages(stages)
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
    if trajectory_format != "tum":
        from hybridnav.datasets.trajectory_formats import convert_trajectories

        for r in results:
            if r.ok and r.out_dir is not None:
                convert_trajectories(Path(r.out_dir), OutputFormat(trajectory_format))
    raise typer.Exit(batch_exit_code(results))


def parse_stages(value: str | None) -> list[str] | None:
    """``--stages a,b`` as names; ``None`` when the option is absent.

    An empty value (``--stages ""``), an empty item (``a,,b``) or a name given
    twice is a mistake, not a request for every stage.

    Raises:
        ConfigError: naming ``--stages`` and the problem.
    """
    from hybridnav.datasets.errors import ConfigError

    if value is None:
        return None
    names = [s.strip() for s in value.split(",")]
    if any(not n for n in names):
        raise ConfigError("--stages", f"empty stage name in {value!r} (give e.g. ingest,fuse)")
    if len(set(names)) != len(names):
        raise ConfigError("--stages", f"a stage is named twice in {value!r}")
    return names


def batch_exit_code(results: Sequence[JobResult], own_codes: bool = False) -> int:
    """The exit code of a batch (README *Exit codes*, docs/safety.md).

    0 when every job is ok; 2 when nothing was applicable (every dataset's
    selected stages are for another kind of session), with a line on stderr
    saying so; 1 when a dataset failed, or with ``own_codes`` (a one-dataset
    command such as ``calibrate``) the failed jobs' own code when they agree
    (3 for an untrustworthy calibration, 2 for bad input); ``DEGRADED_EXIT_CODE``
    when every job completed but a result is degraded.
    """
    from hybridnav.datasets.limits import printable

    failed = [r for r in results if not r.ok]
    if failed:
        codes = {r.exit_code for r in failed}
        return codes.pop() if own_codes and len(codes) == 1 and 0 not in codes else 1
    if results and all(r.not_applicable and not r.stages for r in results):
        stages = ", ".join(sorted({s for r in results for s in r.not_applicable}))
        names = ", ".join(printable(r.name or r.dataset, 60) for r in results)
        Console(stderr=True, highlight=False).print(
            f"error: {stages} does not apply to {names} (another kind of session): nothing ran",
            markup=False,
        )
        return 2
    if any(r.status == "degraded" for r in results):
        return DEGRADED_EXIT_CODE
    return 0


DEGRADED_EXIT_CODE = 6
"""``run``'s exit code when every job completed but a result is ``degraded``
(docs/decisions/21-*): a result the tool cannot trust is never a plain success (SPEC §5)."""


def register(app: typer.Typer) -> None:
    """Add ``run`` to ``app``."""
    app.command("run")(run)

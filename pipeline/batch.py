"""A batch of datasets: check everything shared once, then run one job per dataset.

This is the programmatic form of ``hybridnav run`` (the demo command and
tests call it too)::

    specs = prepare_jobs([Path("sim/nav")], Path("out"), config=Path("run.yaml"))
    results = run_batch(specs, LocalExecutor(workers=2))

What is common to all jobs (the config file, ``--stages``, ``--calibration``)
is checked here, before any job starts, so that a typo fails at once with one
line instead of once per dataset; what belongs to one dataset (can it be
opened?) is the job's, so one broken dataset fails alone.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from pathlib import Path

from hybridnav.pipeline.config import (
    check_sections,
    load_run_config,
    read_config_file,
    run_config_model,
)
from hybridnav.pipeline.errors import ConfigError
from hybridnav.pipeline.executors import Executor, OnEvent
from hybridnav.pipeline.plan import check_selection, stages_to_load
from hybridnav.pipeline.progress import discard
from hybridnav.pipeline.registry import STAGES, Registry, load_stages
from hybridnav.pipeline.runner import DEFAULT_OPENER, JobResult, JobSpec


def prepare_jobs(
    datasets: Sequence[Path],
    out: Path,
    *,
    config: Path | None = None,
    stages: Sequence[str] | None = None,
    calibration: Path | None = None,
    registry: Registry = STAGES,
    opener: str = DEFAULT_OPENER,
) -> list[JobSpec]:
    """One ``JobSpec`` per dataset, after checking the options they share.

    Args:
        datasets: dataset paths (native folders, bags); each becomes one job.
        out: the OUT folder; dataset ``NAME`` writes ``OUT/NAME/``.
        config: a YAML or TOML run config, or ``None`` for all defaults.
        stages: stage names to run (their needs are added), or ``None`` for all.
        calibration: a ``calibration.yaml`` handed to the stages (fuse uses its T_CL).
        registry: the stage registry (tests pass their own).
        opener: ``"module:function"`` opening a dataset for a run.

    Raises:
        ConfigError: no dataset, a dataset given twice, an unknown stage, an
            invalid config file or a missing calibration file.
        StageError: a stage module that is needed cannot be loaded.
    """
    if not datasets:
        raise ConfigError("DATASET", "give at least one dataset")
    seen: dict[Path, Path] = {}
    for path in datasets:
        resolved = Path(path).resolve()
        if resolved in seen:
            raise ConfigError(path, f"dataset given twice (also as {seen[resolved]})")
        seen[resolved] = Path(path)
    check_selection(stages, list(registry))
    if calibration is not None and not Path(calibration).is_file():
        raise ConfigError(calibration, "calibration file not found")
    if calibration is not None:  # a file without T_CL fails now, not in the fuse stage
        from hybridnav.datasets.calibration_file import read_calibration

        read_calibration(Path(calibration))
    raw = read_config_file(config) if config is not None else {}
    check_sections(raw, list(registry), config)
    loaded = load_stages(stages_to_load(stages, raw, list(registry)), registry)
    effective = load_run_config(config, run_config_model(loaded))
    data = effective.model_dump(mode="json")
    return [
        JobSpec(
            dataset=str(path),
            out=str(out),
            config=data,
            stages=tuple(stages) if stages is not None else None,
            calibration=str(calibration) if calibration is not None else None,
            registry=tuple(registry.items()),
            opener=opener,
        )
        for path in datasets
    ]


def run_batch(
    specs: Sequence[JobSpec],
    executor: Executor,
    on_event: OnEvent = discard,
    on_result: Callable[[JobResult], None] | None = None,
) -> list[JobResult]:
    """Run every job on ``executor``; results in the order of ``specs``.

    Args:
        specs: the jobs (from ``prepare_jobs``).
        executor: a ``LocalExecutor`` or ``DaskExecutor``.
        on_event: called with every progress event of every job.
        on_result: called with each result as its job finishes.
    """
    by_dataset = {}
    for result in executor.run(specs, on_event):
        by_dataset[result.dataset] = result
        if on_result is not None:
            on_result(result)
    return [by_dataset[s.dataset] for s in specs]

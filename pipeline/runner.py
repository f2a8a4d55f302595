"""Run one dataset through its stages with caching: the body of every job.

``run_job(spec, send)`` is what an executor calls in a worker process: it
opens the dataset, plans the stages, and for each one either reuses the
outputs a valid manifest vouches for or runs the stage in a private work
folder, moves its outputs into ``OUT/<dataset>/`` and writes the manifest
last (see ``pipeline.workspace``).  A job never raises: it returns a
``JobResult`` whose ``error`` is the one line the CLI prints, so a failing
dataset cannot stop the others.  ``JobSpec`` and ``JobResult`` are plain
frozen dataclasses so that they cross process and dask boundaries.
"""

from __future__ import annotations

import shutil
import time
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from hybridnav.datasets.dataset import Dataset
from hybridnav.pipeline.atomic import write_text
from hybridnav.pipeline.cache import config_hash, dataset_fingerprint, file_sha256, stage_key
from hybridnav.pipeline.config import RunConfig, config_to_yaml, parse_run_config, run_config_model
from hybridnav.pipeline.costs import CostMeter
from hybridnav.pipeline.errors import DatasetError, HybridnavError, StageError
from hybridnav.pipeline.plan import Plan, make_plan, stages_to_load
from hybridnav.pipeline.progress import JobReporter, Send, discard
from hybridnav.pipeline.registry import STAGES, load_object, load_stages
from hybridnav.pipeline.stage import Stage, StageContext, degraded_reasons
from hybridnav.pipeline.workspace import (
    CONFIG_YAML,
    Manifest,
    clear_work,
    install_outputs,
    locked,
    new_work_dir,
    outputs_intact,
    read_manifest,
    write_manifest,
)

DEFAULT_OPENER = "hybridnav.stages.ingest:open_for_run"
"""``"module:function"`` with signature ``(path: Path, config: RunConfig) -> Dataset``."""


@dataclass(frozen=True)
class JobSpec:
    """One dataset's job, as plain data.

    Attributes:
        dataset: the dataset path as the user gave it (also the job's id).
        out: the OUT folder; the job writes ``OUT/<dataset name>/``.
        config: the effective run config as JSON-able data (validated again in the job).
        stages: stage names from ``--stages``, or ``None`` for all.
        calibration: the ``--calibration`` file, if any.
        registry: the stage registry, ``(name, "module:STAGE")`` in run order.
        opener: ``"module:function"`` that opens the dataset.
    """

    dataset: str
    out: str
    config: dict[str, Any] = field(default_factory=dict)
    stages: tuple[str, ...] | None = None
    calibration: str | None = None
    registry: tuple[tuple[str, str], ...] = tuple(STAGES.items())
    opener: str = DEFAULT_OPENER


StageStatus = Literal["run", "cached", "failed"]


@dataclass(frozen=True)
class StageOutcome:
    """What happened to one stage of a job."""

    stage: str
    status: StageStatus
    wall_s: float = 0.0
    notes: tuple[str, ...] = ()


@dataclass(frozen=True)
class JobResult:
    """The outcome of one job, for the summary table.

    Attributes:
        dataset: the dataset path as given.
        name: the dataset's name (``None`` if it could not be opened).
        ok: whether every planned stage completed.
        stages: each planned stage's outcome, in run order (up to the failing one).
        not_applicable: selected stages left out for the dataset's kind.
        wall_s: elapsed time of the whole job.
        skipped_records: records the readers skipped (corrupt images, NaN samples).
        error: the one-line error of a failed job.
        traceback: the traceback of an unexpected (non-hybridnav) error, for bug reports.
        out_dir: ``OUT/<dataset name>/`` when known.
    """

    dataset: str
    name: str | None
    ok: bool
    stages: tuple[StageOutcome, ...] = ()
    not_applicable: tuple[str, ...] = ()
    wall_s: float = 0.0
    skipped_records: int = 0
    error: str | None = None
    traceback: str | None = None
    out_dir: str | None = None
    degraded: tuple[str, ...] = ()
    """Why a completed job's result cannot be trusted (stage notes made by
    ``stage.degraded_note``, of run and cached stages alike); empty: ok."""

    @property
    def status(self) -> str:
        """``ok``, ``degraded`` (completed, but a stage does not trust its result) or ``failed``."""
        return "failed" if not self.ok else ("degraded" if self.degraded else "ok")

    def count(self, status: StageStatus) -> int:
        """How many stages ended with ``status``."""
        return sum(1 for s in self.stages if s.status == status)


def _check_name(ds: Dataset) -> str:
    name = ds.name
    if name in ("", ".", "..") or "/" in name or "\\" in name or name.startswith("."):
        raise DatasetError(ds.root, f"dataset name {name!r} cannot be a folder name under OUT")
    return name


def _written(work_dir: Path, output: str) -> bool:
    """Whether a promised output exists: a file name, or a glob (``figures/*.png``) matching one."""
    if any(c in output for c in "*?["):
        return any(p.is_file() for p in work_dir.glob(output))
    return (work_dir / output).is_file()


class _Job:
    """State of one running job (kept small: the dataset, the plan, keys so far)."""

    def __init__(self, spec: JobSpec, reporter: JobReporter) -> None:
        self.spec = spec
        self.reporter = reporter
        registry = dict(spec.registry)
        names = stages_to_load(spec.stages, spec.config, list(registry))
        self.stages = load_stages(names, registry)
        self.config: RunConfig = parse_run_config(spec.config, run_config_model(self.stages))
        self.calibration = Path(spec.calibration) if spec.calibration else None
        self.outcomes: list[StageOutcome] = []
        self.keys: dict[str, str] = {}
        self.duration: float | None = None
        self.skipped = 0

    def run(self, ds: Dataset, out_dir: Path, plan: Plan) -> None:
        """Run or reuse every planned stage (the caller holds the folder's lock)."""
        clear_work(out_dir)
        write_text(out_dir / CONFIG_YAML, config_to_yaml(self.config))
        root = Path(self.spec.dataset)
        out = Path(self.spec.out).resolve()
        exclude = out if out.is_relative_to(root.resolve()) else None
        base = {"dataset": dataset_fingerprint(root, exclude)}
        if self.calibration is not None:
            base["calibration"] = file_sha256(self.calibration)
        for stage in plan.stages:
            inputs = {"config": config_hash(self.config.section(stage.name)), **base}
            inputs.update({f"stage:{n}": self.keys[n] for n in plan.needs[stage.name]})
            self.keys[stage.name] = stage_key(stage.name, stage.version, inputs)
            self.reporter.stage_started(stage.name)
            previous = read_manifest(out_dir, stage.name)
            if (
                previous is not None
                and previous.key == self.keys[stage.name]
                and outputs_intact(out_dir, previous)
            ):
                self._reuse(previous)
                continue
            self._execute(stage, ds, out_dir, inputs, previous)

    def _reuse(self, manifest: Manifest) -> None:
        if manifest.data_duration_s is not None:
            self.duration = manifest.data_duration_s
        self.skipped = max(self.skipped, manifest.skipped_records)
        self.outcomes.append(StageOutcome(manifest.stage, "cached", 0.0, tuple(manifest.notes)))
        self.reporter.stage_finished(manifest.stage, "cached")

    def _execute(
        self,
        stage: Stage,
        ds: Dataset,
        out_dir: Path,
        inputs: dict[str, str],
        previous: Manifest | None,
    ) -> None:
        work_dir = new_work_dir(out_dir, stage.name)
        ctx = StageContext(
            dataset=ds,
            out_dir=out_dir,
            work_dir=work_dir,
            config=self.config.section(stage.name),
            calibration=self.calibration,
            progress=self.reporter.progress,
            data_duration_s=self.duration,
        )
        try:
            with CostMeter() as meter:
                stage.run(ctx)
            missing = [o for o in stage.outputs if not _written(work_dir, o)]
            if missing:
                raise StageError(f"did not write {', '.join(missing)}")
            outputs = install_outputs(stage.name, work_dir, out_dir, previous)
        except Exception:
            shutil.rmtree(work_dir, ignore_errors=True)
            self.outcomes.append(StageOutcome(stage.name, "failed", 0.0, tuple(ctx.notes)))
            raise
        self.duration = ctx.data_duration_s if ctx.data_duration_s is not None else self.duration
        self.skipped = max(self.skipped, len(ds.skips))
        write_manifest(
            out_dir,
            Manifest(
                stage=stage.name,
                version=stage.version,
                key=self.keys[stage.name],
                inputs=inputs,
                outputs=outputs,
                cost=meter.cost,
                config=ctx.config.model_dump(mode="json"),
                data_duration_s=self.duration,
                notes=list(ctx.notes),
                skipped_records=self.skipped,
            ),
        )
        self.outcomes.append(StageOutcome(stage.name, "run", meter.cost.wall_s, tuple(ctx.notes)))
        self.reporter.stage_finished(stage.name, "run")


def run_job(spec: JobSpec, send: Send = discard) -> JobResult:
    """Run one dataset's job; every error becomes a failed ``JobResult`` (never raises).

    Args:
        spec: the job.
        send: where progress events go (see ``pipeline.progress``).
    """
    t0 = time.perf_counter()
    reporter = JobReporter(spec.dataset, send)
    name: str | None = None
    out_dir: Path | None = None
    job: _Job | None = None
    plan: Plan | None = None
    error: str | None = None
    trace: str | None = None
    try:
        job = _Job(spec, reporter)
        opener = load_object(spec.opener)
        ds: Dataset = opener(Path(spec.dataset), job.config)
        name = _check_name(ds)
        plan = make_plan(job.stages, spec.stages, ds.info.kind)
        reporter.job_started(name, len(plan.stages))
        out_dir = Path(spec.out) / name
        with locked(out_dir):
            job.run(ds, out_dir, plan)
    except HybridnavError as exc:
        error = str(exc)
    except Exception as exc:
        error = f"{type(exc).__name__}: {exc}"
        trace = traceback.format_exc()
    failed = job.outcomes[-1] if job is not None and job.outcomes else None
    if error is not None and failed is not None and failed.status == "failed":
        error = f"stage {failed.stage}: {error}"
    return JobResult(
        dataset=spec.dataset,
        name=name,
        ok=error is None,
        stages=tuple(job.outcomes) if job is not None else (),
        not_applicable=plan.not_applicable if plan is not None else (),
        wall_s=round(time.perf_counter() - t0, 3),
        skipped_records=job.skipped if job is not None else 0,
        error=error,
        traceback=trace,
        out_dir=str(out_dir) if out_dir is not None else None,
        degraded=tuple(
            r for o in (job.outcomes if job is not None else []) for r in degraded_reasons(o.notes)
        ),
    )

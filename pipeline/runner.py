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

from hybridnav.datasets.atomic import write_text
from hybridnav.datasets.confine import overlap
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.errors import DatasetError, HybridnavError, StageError
from hybridnav.datasets.limits import name_problem, printable
from hybridnav.pipeline.cache import config_hash, dataset_fingerprint, file_sha256, stage_key
from hybridnav.pipeline.code_digest import code_digest
from hybridnav.pipeline.config import RunConfig, config_to_yaml, parse_run_config, run_config_model
from hybridnav.pipeline.costs import CostMeter
from hybridnav.pipeline.invariants import io_problem
from hybridnav.pipeline.plan import Plan, make_plan, stages_to_load
from hybridnav.pipeline.progress import JobReporter, Send, discard
from hybridnav.pipeline.registry import STAGES, load_object, load_stages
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
from hybridnav.stages.contract import Stage, StageContext, StageRecord, degraded_reasons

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
        rebuild: run the selected stages again whatever their keys, and take every other
            planned stage as it is on disk (its manifest), never recomputing it:
            ``hybridnav report OUT``.  The run's ``config.yaml`` is left as it is.
    """

    dataset: str
    out: str
    config: dict[str, Any] = field(default_factory=dict)
    stages: tuple[str, ...] | None = None
    calibration: str | None = None
    registry: tuple[tuple[str, str], ...] = tuple(STAGES.items())
    opener: str = DEFAULT_OPENER
    rebuild: bool = False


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
        exit_code: the documented exit code of the error (0 when ok; 3 for an
            untrustworthy calibration, 2 for bad input, see ``pipeline.errors``).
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
    exit_code: int = 0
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
    """The dataset's name, refused unless it is a safe folder name and terminal text."""
    problem = name_problem(ds.name)
    if problem is not None:
        shown = printable(ds.name, 40)
        raise DatasetError(ds.root, f"dataset name '{shown}' {problem}: it names OUT/<name>/")
    return ds.name


def _check_not_input(out_dir: Path, dataset: Path) -> None:
    """A job never writes into its own input (``pipeline.invariants`` checks the whole
    batch before it starts; this guards a job run on its own)."""
    if overlap(out_dir, dataset):
        raise DatasetError(dataset, f"{out_dir} overlaps the dataset: inputs are never modified")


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
        self.records: list[StageRecord] = []

    def run(self, ds: Dataset, out_dir: Path, plan: Plan) -> None:
        """Run or reuse every planned stage (the caller holds the folder's lock)."""
        clear_work(out_dir)
        if not self.spec.rebuild:
            write_text(out_dir / CONFIG_YAML, config_to_yaml(self.config))
        # OUT never lies inside the dataset (pipeline.invariants), so nothing is excluded.
        base = {"dataset": dataset_fingerprint(Path(self.spec.dataset))}
        if self.calibration is not None:
            base["calibration"] = file_sha256(self.calibration)
        selected = set(self.spec.stages or ())
        for stage in plan.stages:
            previous = read_manifest(out_dir, stage.name)
            intact = previous is not None and outputs_intact(out_dir, previous)
            if self.spec.rebuild and stage.name not in selected:
                # Taken as it is on disk (or left out when it never completed).
                if previous is not None and intact:
                    self.keys[stage.name] = previous.key
                    self.reporter.stage_started(stage.name)
                    self._reuse(previous)
                continue
            inputs = {"config": config_hash(self.config.section(stage.name)), **base}
            needs = [n for n in plan.needs[stage.name] if n in self.keys]
            inputs.update({f"stage:{n}": self.keys[n] for n in needs})
            code = code_digest(stage.run.__module__)
            self.keys[stage.name] = stage_key(stage.name, code, inputs)
            self.reporter.stage_started(stage.name)
            fresh = previous is not None and previous.key == self.keys[stage.name]
            if not self.spec.rebuild and intact and fresh:
                self._reuse(previous)
                continue
            self._execute(stage, ds, out_dir, code, inputs, previous)

    def _record(self, manifest: Manifest) -> None:
        cost = manifest.cost
        self.records.append(
            StageRecord(
                stage=manifest.stage,
                wall_s=cost.wall_s,
                cpu_s=cost.cpu_s,
                peak_rss_mb=cost.peak_rss_mb,
                data_duration_s=manifest.data_duration_s,
                notes=tuple(manifest.notes),
            )
        )

    def _reuse(self, manifest: Manifest) -> None:
        if manifest.data_duration_s is not None:
            self.duration = manifest.data_duration_s
        self.skipped = max(self.skipped, manifest.skipped_records)
        self._record(manifest)
        self.outcomes.append(StageOutcome(manifest.stage, "cached", 0.0, tuple(manifest.notes)))
        self.reporter.stage_finished(manifest.stage, "cached")

    def _execute(
        self,
        stage: Stage,
        ds: Dataset,
        out_dir: Path,
        code: str,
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
            earlier=tuple(self.records),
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
        manifest = Manifest(
            stage=stage.name,
            code=code,
            key=self.keys[stage.name],
            inputs=inputs,
            outputs=outputs,
            cost=meter.cost,
            config=ctx.config.model_dump(mode="json"),
            data_duration_s=self.duration,
            notes=list(ctx.notes),
            skipped_records=self.skipped,
        )
        write_manifest(out_dir, manifest)
        self._record(manifest)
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
    code = 0
    try:
        job = _Job(spec, reporter)
        opener = load_object(spec.opener)
        ds: Dataset = opener(Path(spec.dataset), job.config)
        name = _check_name(ds)
        plan = make_plan(job.stages, spec.stages, ds.info.kind)
        reporter.job_started(name, len(plan.stages))
        out_dir = Path(spec.out) / name
        _check_not_input(out_dir, Path(spec.dataset))
        with locked(out_dir):
            job.run(ds, out_dir, plan)
    except HybridnavError as exc:
        error, code = printable(str(exc)), exc.exit_code
    except OSError as exc:
        # Disk full, read-only OUT: the user's problem to fix, not a bug (no traceback).
        error, code = io_problem(exc), 1
    except Exception as exc:
        error, code = printable(f"{type(exc).__name__}: {exc}"), 1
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
        exit_code=code,
        degraded=tuple(
            r for o in (job.outcomes if job is not None else []) for r in degraded_reasons(o.notes)
        ),
    )

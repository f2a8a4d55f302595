"""Progress events: how a job in another process (or on a dask worker) reports what it does.

A job never draws anything: it turns the runner's steps and the stages'
``ctx.progress`` calls into small ``ProgressEvent`` records and hands them to
a ``send`` function, which the executor chooses (a multiprocessing queue for
local processes, ``Worker.log_event`` for dask).  The parent process feeds
them to whatever shows them (the CLI's rich bars).  Advances are coalesced to
at most one event per ``min_interval_s`` per bar, so a loop over a million
IMU samples costs a few hundred events, not a million.
"""

from __future__ import annotations

import dataclasses
import itertools
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Literal

from hybridnav.datasets.progress import Progress

EventKind = Literal["job", "stage", "task", "advance", "task_done"]


@dataclass(frozen=True)
class ProgressEvent:
    """One step of a job, as plain data (picklable and msgpack-able).

    Attributes:
        job: the job's id (the dataset path as given).
        kind: ``job`` (dataset opened: ``name`` and ``total`` = stages planned),
            ``stage`` (``stage`` started, or finished with ``status`` ``run`` or
            ``cached``), ``task`` (a stage opened a bar of ``total`` steps),
            ``advance`` (the bar ``task`` reached ``completed``), ``task_done``.
        stage: the stage concerned, if any.
        task: id of a stage's bar, unique within the job.
        name: dataset name (``job``), bar description (``task``).
        total: stages planned (``job``) or steps of the bar (``task``).
        completed: steps done so far (``advance``).
        status: ``start``, ``run`` or ``cached`` for ``stage`` events.
    """

    job: str
    kind: EventKind
    stage: str | None = None
    task: int | None = None
    name: str | None = None
    total: int | None = None
    completed: int | None = None
    status: str | None = None

    def to_dict(self) -> dict[str, Any]:
        """Plain dict, for transports that take no dataclasses (dask's event log)."""
        return dataclasses.asdict(self)

    @classmethod
    def from_dict(cls, data: dict[str, Any]) -> ProgressEvent:
        """Inverse of ``to_dict``; keys a transport added (dask adds ``worker``) are dropped."""
        names = {f.name for f in dataclasses.fields(cls)}
        return cls(**{k: v for k, v in data.items() if k in names})


Send = Callable[[ProgressEvent], None]


def discard(event: ProgressEvent) -> None:
    """A ``Send`` that drops every event (no display attached)."""


class _EventProgress(Progress):
    """A stage's progress bar that sends coalesced ``advance`` events."""

    def __init__(self, reporter: JobReporter, task: int, total: int) -> None:
        self._reporter = reporter
        self._task = task
        self._total = total
        self._done = 0
        self._sent_at = 0.0
        self._closed = False

    def advance(self, steps: int = 1) -> None:
        self._done += steps
        now = time.monotonic()
        if now - self._sent_at >= self._reporter.min_interval_s or self._done >= self._total:
            self._sent_at = now
            self._reporter.emit("advance", task=self._task, completed=self._done)

    def close(self) -> None:
        if not self._closed:
            self._closed = True
            self._reporter.emit("advance", task=self._task, completed=self._done)
            self._reporter.emit("task_done", task=self._task)


class JobReporter:
    """Turns one job's steps into ``ProgressEvent``s for ``send``."""

    def __init__(self, job: str, send: Send = discard, min_interval_s: float = 0.1) -> None:
        self.job = job
        self.send = send
        self.min_interval_s = min_interval_s
        self._stage: str | None = None
        self._ids = itertools.count()

    def emit(self, kind: EventKind, **fields: Any) -> None:
        """Send one event of this job (the current stage filled in)."""
        fields.setdefault("stage", self._stage)
        self.send(ProgressEvent(job=self.job, kind=kind, **fields))

    def job_started(self, name: str, planned: int) -> None:
        """The dataset ``name`` is open and ``planned`` stages will be run or reused."""
        self.emit("job", name=name, total=planned)

    def stage_started(self, stage: str) -> None:
        self._stage = stage
        self.emit("stage", status="start")

    def stage_finished(self, stage: str, status: str) -> None:
        self.emit("stage", stage=stage, status=status)
        self._stage = None

    def progress(self, total: int, description: str) -> Progress:
        """The ``ctx.progress`` factory handed to stages."""
        task = next(self._ids)
        self.emit("task", task=task, name=description, total=int(total))
        return _EventProgress(self, task, int(total))

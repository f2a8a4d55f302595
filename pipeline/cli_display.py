"""What the CLI shows while a batch runs and after it: rich progress bars and the summary table.

CLI-side only (library code never draws).  ``BatchProgress.handle`` takes the
``ProgressEvent``s that jobs send from their processes: one bar per dataset
counts its stages, and each stage's own bars (``ctx.progress``) appear under
it while they run.  ``handle`` may be called from another thread (dask's
event loop), so it takes a lock.
"""

from __future__ import annotations

import threading
from collections.abc import Sequence
from pathlib import Path

from hybridnav.pipeline.progress import ProgressEvent
from hybridnav.pipeline.runner import JobResult
from rich.console import Console
from rich.progress import (
    BarColumn,
    MofNCompleteColumn,
    Progress,
    SpinnerColumn,
    TaskID,
    TextColumn,
    TimeElapsedColumn,
)
from rich.table import Table
from rich.text import Text


class BatchProgress:
    """Live progress of a batch: use as a context manager and pass ``handle`` as ``on_event``."""

    def __init__(self, datasets: Sequence[str], console: Console) -> None:
        self._bars = Progress(
            SpinnerColumn(),
            TextColumn("{task.description}", markup=False),
            BarColumn(),
            MofNCompleteColumn(),
            TimeElapsedColumn(),
            console=console,
            transient=True,
        )
        self._lock = threading.Lock()
        self._names = {d: d for d in datasets}
        self._jobs: dict[str, TaskID] = {
            d: self._bars.add_task(f"{d}: waiting", total=None) for d in datasets
        }
        self._tasks: dict[tuple[str, int], TaskID] = {}

    def __enter__(self) -> BatchProgress:
        self._bars.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._bars.stop()

    def handle(self, event: ProgressEvent) -> None:
        """Show one event of a job."""
        with self._lock:
            job = self._jobs.get(event.job)
            if job is None:
                return
            if event.kind == "job":
                self._names[event.job] = event.name or event.job
                self._bars.update(job, total=event.total, description=f"{event.name}: opened")
            elif event.kind == "stage":
                name = self._names[event.job]
                if event.status == "start":
                    self._bars.update(job, description=f"{name}: {event.stage}")
                else:
                    self._bars.update(job, advance=1, description=f"{name}: {event.stage} done")
            elif event.kind == "task" and event.task is not None:
                label = f"  {self._names[event.job]} {event.stage}: {event.name}"
                self._tasks[(event.job, event.task)] = self._bars.add_task(label, total=event.total)
            elif event.kind == "advance" and event.task is not None:
                task = self._tasks.get((event.job, event.task))
                if task is not None:
                    self._bars.update(task, completed=event.completed)
            elif event.kind == "task_done" and event.task is not None:
                task = self._tasks.pop((event.job, event.task), None)
                if task is not None:
                    self._bars.remove_task(task)

    def finished(self, result: JobResult) -> None:
        """Mark a job's bar done when its result arrives."""
        with self._lock:
            job = self._jobs.get(result.dataset)
            if job is not None:
                state = "ok" if result.ok else "FAILED"
                name = result.name or result.dataset
                self._bars.update(job, description=f"{name}: {state}")
                self._bars.stop_task(job)


def summary_table(results: Sequence[JobResult]) -> Table:
    """One row per dataset: status, stages run and cached, time, skipped records, message."""
    table = Table(title="hybridnav run", show_lines=False)
    table.add_column("dataset", overflow="fold")
    table.add_column("status")
    table.add_column("run", justify="right")
    table.add_column("cached", justify="right")
    table.add_column("time", justify="right")
    table.add_column("skipped", justify="right")
    table.add_column("message", overflow="fold")
    for r in results:
        same = r.name is None or r.name == Path(r.dataset).name
        label = r.dataset if same else f"{r.name} ({r.dataset})"
        status = {
            "ok": "[green]ok[/green]",
            "degraded": "[bold yellow]degraded[/bold yellow]",
            "failed": "[bold red]FAILED[/bold red]",
        }[r.status]
        if r.degraded:
            message = "; ".join(r.degraded)
        elif r.ok:
            message = f"not applicable: {', '.join(r.not_applicable)}" if r.not_applicable else ""
        else:
            message = r.error or ""
        table.add_row(
            Text(label),
            status,
            str(r.count("run")),
            str(r.count("cached")),
            f"{r.wall_s:.1f} s",
            str(r.skipped_records),
            Text(message),
        )
    return table

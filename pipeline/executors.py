"""Where jobs run: local worker processes, or a dask.distributed cluster.

Both executors take ``JobSpec``s and yield ``JobResult``s as jobs finish,
passing every ``ProgressEvent`` to ``on_event`` in the parent (which may be
called from another thread: dask calls it from the client's event loop).

* ``LocalExecutor`` (``pipeline.local_workers``) runs jobs on ``workers``
  long-lived local processes; a crashing job fails only its own dataset.
* ``DaskExecutor`` submits each job as one task to the scheduler at
  ``scheduler``, or to a ``LocalCluster`` it starts (``workers`` processes of
  one thread each).  Workers send events with ``Worker.log_event`` on a topic
  unique to this batch, and the client subscribes to it.  Workers must have
  hybridnav installed and see the same paths (datasets, OUT) as the client.
"""

from __future__ import annotations

import os
import uuid
from collections.abc import Callable, Iterator, Sequence
from typing import Any, Protocol

from hybridnav.datasets.errors import ConfigError
from hybridnav.pipeline.local_workers import LocalExecutor
from hybridnav.pipeline.progress import ProgressEvent
from hybridnav.pipeline.runner import JobResult, JobSpec, run_job

OnEvent = Callable[[ProgressEvent], None]


class Executor(Protocol):
    """Runs jobs; yields each result as its job finishes."""

    def run(self, specs: Sequence[JobSpec], on_event: OnEvent) -> Iterator[JobResult]: ...


def _dask_entry(spec: JobSpec, topic: str) -> JobResult:
    """Dask task body: run the job, logging events to ``topic`` on the scheduler."""
    from distributed import get_worker

    worker = get_worker()

    def send(event: ProgressEvent) -> None:
        worker.log_event(topic, event.to_dict())

    return run_job(spec, send)


class DaskExecutor:
    """Jobs as dask tasks, on the cluster at ``scheduler`` or on a new ``LocalCluster``."""

    def __init__(self, scheduler: str | None = None, workers: int | None = None) -> None:
        self.scheduler = scheduler
        self.workers = workers

    def _client(self) -> tuple[Any, Any]:
        from distributed import Client, LocalCluster

        if self.scheduler is not None:
            try:
                return Client(self.scheduler, timeout="10s"), None
            except (OSError, TimeoutError) as exc:
                raise ConfigError(
                    "--scheduler", f"cannot reach a dask scheduler ({exc})", self.scheduler
                ) from exc
        n = max(1, self.workers or os.cpu_count() or 1)
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None
        )
        return Client(cluster), cluster

    def run(self, specs: Sequence[JobSpec], on_event: OnEvent) -> Iterator[JobResult]:
        from distributed import as_completed

        client, cluster = self._client()
        topic = f"hybridnav-progress-{uuid.uuid4().hex}"
        try:
            client.subscribe_topic(topic, lambda ev: on_event(ProgressEvent.from_dict(ev[1])))
            futures = {
                client.submit(
                    _dask_entry, spec, topic, pure=False, key=f"hybridnav-{i}-{topic}"
                ): spec
                for i, spec in enumerate(specs)
            }
            for future in as_completed(futures):
                try:
                    yield future.result()
                except Exception as exc:
                    spec = futures[future]
                    error = f"dask task failed: {type(exc).__name__}: {exc}"
                    yield JobResult(dataset=spec.dataset, name=None, ok=False, error=error)
        finally:
            client.unsubscribe_topic(topic)
            client.close()
            if cluster is not None:
                cluster.close()


def make_executor(kind: str, scheduler: str | None, workers: int | None) -> Executor:
    """The executor of ``--executor``/``--scheduler``: a scheduler address implies dask."""
    if scheduler is not None or kind == "dask":
        return DaskExecutor(scheduler, workers)
    if kind == "local":
        return LocalExecutor(workers)
    raise ConfigError("--executor", f"unknown executor {kind!r}: use local or dask")

"""The contract between the runner and a stage (docs/interfaces.md).

A stage is a pure function of its inputs and its config: it reads the
dataset (and the outputs of the stages it needs, from ``ctx.out_dir``) and
writes its outputs into ``ctx.work_dir``, a private folder the runner gives
it.  Only when the stage returns does the runner move those files into
``OUT/<dataset>/`` (each with an atomic rename) and write the stage's
manifest last; so an interrupted stage leaves nothing that a later run
would trust, and a stage never has to think about atomicity itself.
"""

from __future__ import annotations

from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Protocol

from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.progress import Progress, no_progress
from pydantic import BaseModel


class RunSections(Protocol):
    """What a stage may ask of the whole run config: one stage's section by name.

    The runner's ``RunConfig`` satisfies it; stages type against this protocol so that
    they never import the runner (the layers run one way, docs/development.md).
    """

    def section(self, stage: str) -> BaseModel:
        """The config section of ``stage``."""
        ...


@dataclass(frozen=True)
class StageRecord:
    """What the runner knows of a stage that ran, or was reused, earlier in the same job.

    The report shows these (costs, notes) without reading the runner's manifests itself:
    a stage sees the run only through its context.
    """

    stage: str
    wall_s: float
    cpu_s: float
    peak_rss_mb: float
    data_duration_s: float | None
    notes: tuple[str, ...] = ()


DEGRADED_PREFIX = "degraded: "
"""Start of a stage note that says its result cannot be trusted (see ``degraded_note``)."""


def degraded_note(reason: str) -> str:
    """A note marking the stage's result untrustworthy, with the reason (decision 21)."""
    return DEGRADED_PREFIX + reason


def degraded_reasons(notes: Iterable[str]) -> list[str]:
    """The reasons of the degraded notes among ``notes`` (also read back from manifests)."""
    return [n[len(DEGRADED_PREFIX) :] for n in notes if n.startswith(DEGRADED_PREFIX)]


@dataclass
class StageContext:
    """Everything a stage may use.

    Attributes:
        dataset: the opened input dataset.
        out_dir: ``OUT/<dataset>/``, holding the finished outputs of earlier stages.
        work_dir: where this stage writes its outputs (moved into ``out_dir`` on success).
        config: the stage's own section of the run config.
        calibration: a calibration file given on the command line (``--calibration``).
        progress: factory of progress reporters for long loops.
        notes: free-form messages (warnings, skipped-factor counts) the stage wants in the
            run summary and the report; the runner stores them in the manifest.  A note
            made by ``degraded_note`` marks the stage's result untrustworthy: the dataset's
            status becomes ``degraded`` with it as a reason.
        data_duration_s: time span of the dataset's records in seconds, once a stage
            has measured it (the ingest stage sets it; later stages may read it); the
            runner stores it in every manifest for the report's time-over-real-time.
        earlier: the stages of this job before this one (run or reused), in run order.
    """

    dataset: Dataset
    out_dir: Path
    work_dir: Path
    config: BaseModel
    calibration: Path | None = None
    progress: Callable[[int, str], Progress] = no_progress
    notes: list[str] = field(default_factory=list)
    data_duration_s: float | None = None
    earlier: tuple[StageRecord, ...] = ()


@dataclass(frozen=True)
class Stage:
    """One step of the pipeline.

    Attributes:
        name: short name used by ``--stages`` and in the config file.
        kinds: dataset kinds (``calibration``, ``navigation``) the stage applies to.
        needs: stages whose outputs this one reads (they run first, their cache
            keys enter this one's).
        outputs: file names the stage promises to write (more may be written;
            these are checked).
        run: the stage function.
        config_model: the pydantic model of the stage's config section.
    """

    name: str
    kinds: tuple[str, ...]
    needs: tuple[str, ...]
    outputs: tuple[str, ...]
    run: Callable[[StageContext], None]
    config_model: type[BaseModel]

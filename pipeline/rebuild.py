"""Rebuild the reports of a finished run from its stage outputs (``hybridnav report OUT``).

The rebuild is a job of the runner (``JobSpec.rebuild``): the report stage runs
again, every stage before it is taken from its manifest as it is on disk and never
recomputed, and the runner does the locking, the atomic install of the outputs and
the report's manifest, exactly as in ``hybridnav run``.  The dataset is reopened
(for the images and scans of the recording) with the ingest options of the run's
``config.yaml``; only its ``ingest`` and ``report`` sections are read, so that a
later change to another stage's config model does not stop a rebuild.
"""

from __future__ import annotations

import json
from pathlib import Path

from hybridnav.datasets.errors import InputError, StageError
from hybridnav.pipeline.config import read_config_file
from hybridnav.pipeline.progress import Send, discard
from hybridnav.pipeline.runner import JobResult, JobSpec, run_job
from hybridnav.pipeline.workspace import CONFIG_YAML, MANIFEST_DIR

REBUILT = ("report",)
"""The stages a rebuild runs again."""


def dataset_folders(out: Path) -> list[Path]:
    """``OUT/<dataset>/`` folders of a run (those with a config and manifests), sorted."""
    if not out.is_dir():
        raise InputError(out, "no such output folder")
    found = sorted(
        p for p in out.iterdir() if (p / CONFIG_YAML).is_file() and (p / MANIFEST_DIR).is_dir()
    )
    if not found:
        raise InputError(out, "no run outputs here (no <dataset>/config.yaml with manifests)")
    return found


def _sources(out_dir: Path) -> tuple[Path, Path | None]:
    """The dataset path and the ``--calibration`` file of the run that made ``out_dir``."""
    previous = out_dir / "metrics.json"
    if previous.is_file():
        data = json.loads(previous.read_text(encoding="utf-8"))["dataset"]
        calibration = data.get("calibration")
        return Path(data["root"]), Path(calibration) if calibration else None
    inspect = out_dir / "inspect.json"
    if not inspect.is_file():
        raise InputError(out_dir, "neither metrics.json nor inspect.json names the dataset")
    return Path(json.loads(inspect.read_text(encoding="utf-8"))["root"]).resolve(), None


def rebuild(out_dir: Path, send: Send = discard) -> JobResult:
    """Run the report stage of ``OUT/<dataset>/`` again on the outputs already there.

    Raises:
        InputError: the folder does not name its dataset, or the dataset is gone.
        StageError: the rebuilt job failed, or the dataset now has another name.
    """
    root, calibration = _sources(out_dir)
    saved = read_config_file(out_dir / CONFIG_YAML)
    spec = JobSpec(
        dataset=str(root),
        out=str(out_dir.parent),
        config={name: saved[name] for name in ("ingest", "report") if name in saved},
        stages=REBUILT,
        calibration=str(calibration) if calibration is not None else None,
        rebuild=True,
    )
    result = run_job(spec, send)
    if result.out_dir is not None and Path(result.out_dir).resolve() != out_dir.resolve():
        raise StageError(f"{out_dir}: the dataset {root} is now named {result.name!r}")
    if not result.ok:
        raise StageError(f"{out_dir}: {result.error}")
    return result

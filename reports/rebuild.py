"""Rebuild the reports of a finished run from its stage outputs (``hybridnav report OUT``).

No stage is recomputed: the dataset is reopened (for the images and scans of
the rerun recording) with the ingest options of the run's ``config.yaml`` (only
its ``ingest`` and ``report`` sections are read, so a later change to another
stage's config model does not stop a rebuild), and
the report stage runs alone on what the other stages left in
``OUT/<dataset>/``.  Its outputs replace the old ones atomically (work folder,
then rename).  The report's manifest is removed rather than rewritten: the
runner alone computes cache keys, so the next ``hybridnav run`` makes the
report again (it is cheap) instead of trusting one it did not key.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from pathlib import Path

from hybridnav.datasets.errors import InputError
from hybridnav.datasets.progress import Progress, no_progress
from hybridnav.pipeline.config import parse_run_config, read_config_file, run_config_model
from hybridnav.pipeline.registry import load_stages
from hybridnav.pipeline.workspace import (
    CONFIG_YAML,
    MANIFEST_DIR,
    install_outputs,
    locked,
    new_work_dir,
    read_manifest,
)
from hybridnav.reports.config import ReportConfig
from hybridnav.reports.stage import STAGE
from hybridnav.stages.contract import StageContext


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


def rebuild(out_dir: Path, progress: Callable[[int, str], Progress] = no_progress) -> Path:
    """Rebuild every report file of ``OUT/<dataset>/``; return the path of ``report.html``."""
    from hybridnav.stages.ingest import open_for_run

    root, calibration = _sources(out_dir)
    stages = load_stages(["ingest", "report"])
    saved = read_config_file(out_dir / CONFIG_YAML)
    wanted = {name: saved[name] for name in ("ingest", "report") if name in saved}
    run_config = parse_run_config(wanted, run_config_model(stages), out_dir / CONFIG_YAML)
    dataset = open_for_run(root, run_config)
    config = run_config.section("report")
    with locked(out_dir):
        work = new_work_dir(out_dir, "report")
        ctx = StageContext(
            dataset=dataset,
            out_dir=out_dir,
            work_dir=work,
            config=config if isinstance(config, ReportConfig) else ReportConfig(),
            calibration=calibration,
            progress=progress,
        )
        STAGE.run(ctx)
        install_outputs(STAGE.name, work, out_dir, read_manifest(out_dir, STAGE.name))
    return out_dir / "report.html"

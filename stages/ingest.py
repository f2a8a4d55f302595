"""The ingest stage: open and validate a dataset, write what it holds as ``inspect.json``.

Every other stage reads the dataset itself (``ctx.dataset``), so ingest's job
is the check a user wants before trusting anything downstream: it streams
every sensor once (decoding the first image of each camera, every image when
told to), counts skipped
records, lists every problem with its file and record, and measures the
data's time span, which the runner records in every manifest for the
report's time-over-real-time.  Its config also says how a bag is read
(topics, extrinsics), so that changing it invalidates every later stage.
"""

from __future__ import annotations

from pathlib import Path

from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.errors import ConfigError
from hybridnav.datasets.topics import BagOptions
from hybridnav.stages.contract import RunSections, Stage, StageContext
from pydantic import BaseModel, ConfigDict, Field, model_validator

INSPECT_JSON = "inspect.json"


class IngestConfig(BaseModel):
    """Config section ``ingest:``: how a dataset is opened and how thoroughly it is checked."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    decode_images: bool = False
    """Decode every image while checking (finds corrupt PNGs, wrong sizes).  ``false`` (the
    default) decodes each camera's first image (size and type in ``inspect.json``) and
    gives the others the reader's cheap checks (present, PNG/JPEG start and end markers):
    the stages that need the pixels decode them, and skip and count one that fails, so a
    run decodes every image once instead of twice (docs/decisions/25-*.md)."""
    bag: BagOptions = Field(default_factory=BagOptions)
    """How a ROS 1/ROS 2 bag or MCAP file is read (topics, extrinsics, name, kind, stand);
    ignored for native folders.  Relative paths are relative to the config file."""
    bag_file: Path | None = None
    """A topic mapping file (YAML, the keys of ``bag``) to read instead of ``bag``; the
    same file ``hybridnav inspect`` takes."""

    @model_validator(mode="after")
    def _one_source(self) -> IngestConfig:
        if self.bag_file is not None and self.bag != BagOptions():
            raise ValueError("give bag options either inline (bag) or as bag_file, not both")
        return self

    def bag_options(self) -> BagOptions | None:
        """The bag options to open the dataset with (``None``: all defaults)."""
        if self.bag_file is not None:
            from hybridnav.datasets.topics import load_bag_options

            return load_bag_options(self.bag_file)
        return None if self.bag == BagOptions() else self.bag


def open_for_run(path: Path, config: RunSections) -> Dataset:
    """Open ``path`` for a run with the options of the ``ingest`` section (the runner's opener)."""
    from hybridnav.datasets.open import open_dataset

    section = config.section("ingest")
    if not isinstance(section, IngestConfig):
        raise ConfigError("(config)", "the run config has no ingest section", "key 'ingest'")
    return open_dataset(path, section.bag_options())


def run(ctx: StageContext) -> None:
    """Inspect the dataset and write ``inspect.json``."""
    from hybridnav.datasets.inspect import inspect_dataset

    config = ctx.config
    assert isinstance(config, IngestConfig)
    report = inspect_dataset(
        ctx.dataset, decode_images=config.decode_images, progress=ctx.progress, decode_first=True
    )
    (ctx.work_dir / INSPECT_JSON).write_text(report.to_json(), encoding="utf-8")
    ctx.data_duration_s = report.duration_s
    if report.skipped:
        plural = "s" if report.skipped != 1 else ""
        ctx.notes.append(f"{report.skipped} record{plural} skipped (see {INSPECT_JSON})")
    warnings = [p for p in report.problems if p.severity == "warning"]
    if warnings:
        ctx.notes.append(f"{len(warnings)} warnings, first: {warnings[0]}")
    ctx.notes.extend(ctx.dataset.warnings)


STAGE = Stage(
    name="ingest",
    kinds=("calibration", "navigation"),
    needs=(),
    outputs=(INSPECT_JSON,),
    run=run,
    config_model=IngestConfig,
)

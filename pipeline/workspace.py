"""The on-disk workspace of one dataset: ``OUT/<dataset>/``, its manifests and work folders.

Layout::

    OUT/<dataset>/
      <outputs of every stage>          (inspect.json, calibration.yaml, map.ply, ...)
      config.yaml                       the effective run config
      .manifests/<stage>.json           one per completed stage, written LAST
      .work/<stage>-XXXX/               a running stage's private folder
      .lock                             held (flock) by the job writing this folder

A manifest exists only for a stage whose outputs were all moved into place,
and it lists the SHA-256 of each; before new outputs of a stage are moved in,
its old manifest is removed.  So whatever moment a run is killed at, a later
run finds either a manifest whose files match it, or no manifest and
recomputes: no partial file is ever trusted.
"""

from __future__ import annotations

import contextlib
import fcntl
import os
import shutil
import tempfile
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from hybridnav.datasets.atomic import umask_mode, write_text
from hybridnav.datasets.confine import confine_output, is_inside, relative_output
from hybridnav.datasets.errors import StageError
from hybridnav.pipeline.cache import file_sha256
from pydantic import BaseModel, ConfigDict, Field, ValidationError, field_validator

MANIFEST_DIR = ".manifests"
WORK_DIR = ".work"
LOCK_FILE = ".lock"
CONFIG_YAML = "config.yaml"
RESERVED = (MANIFEST_DIR, WORK_DIR, LOCK_FILE, CONFIG_YAML)
"""Names in ``OUT/<dataset>/`` that belong to the runner; no stage may write them."""


class Cost(BaseModel):
    """What one stage run cost, measured in the process that ran it."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    wall_s: float
    """Elapsed time of the stage function."""
    cpu_s: float
    """User + system CPU time of the process (all threads) and of its waited-for children."""
    peak_rss_mb: float
    """Peak resident memory during the stage (VmHWM reset before it where Linux allows)."""


class Manifest(BaseModel):
    """``.manifests/<stage>.json``: proof that a stage completed, and with what."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    stage: str
    code: str
    """Digest of the package version and the source the stage runs (``pipeline.code_digest``)."""
    key: str
    """SHA-256 of stage name, ``code`` and ``inputs`` (see ``pipeline.cache.stage_key``)."""
    inputs: dict[str, str]
    """``config``, ``dataset``, ``calibration`` (when given) and ``stage:<need>`` hashes."""
    outputs: dict[str, str]
    """Relative path (POSIX) -> SHA-256 of every file the stage wrote."""
    cost: Cost
    config: dict[str, Any] = Field(default_factory=dict)
    """The stage's effective config section (what ``inputs["config"]`` hashes)."""
    data_duration_s: float | None = None
    """Time span of the dataset's records, when a stage (ingest) has measured it."""
    notes: list[str] = Field(default_factory=list)
    skipped_records: int = 0
    """Records the dataset's readers had skipped (counted once each) when the stage finished."""

    @field_validator("outputs")
    @classmethod
    def _relative_outputs(cls, v: dict[str, str]) -> dict[str, str]:
        """A manifest is data anybody may have edited: an output outside ``OUT/<name>/``
        (absolute, ``..``) makes the whole manifest invalid, so it is neither trusted
        nor used to delete anything (docs/safety.md)."""
        for rel in v:
            try:
                relative_output(rel)
            except StageError as exc:
                raise ValueError(str(exc)) from exc
        return v


def manifest_path(out_dir: Path, stage: str) -> Path:
    """Where the manifest of ``stage`` lives."""
    return out_dir / MANIFEST_DIR / f"{stage}.json"


def read_manifest(out_dir: Path, stage: str) -> Manifest | None:
    """The manifest of ``stage``, or ``None`` when absent or unreadable (then it is recomputed)."""
    path = manifest_path(out_dir, stage)
    try:
        return Manifest.model_validate_json(path.read_bytes())
    except (OSError, ValidationError, ValueError):
        return None


def read_manifests(out_dir: Path) -> dict[str, Manifest]:
    """Every readable manifest of ``OUT/<dataset>/``, by stage name (sorted)."""
    folder = out_dir / MANIFEST_DIR
    if not folder.is_dir():
        return {}
    found = {}
    for path in sorted(folder.glob("*.json")):
        manifest = read_manifest(out_dir, path.stem)
        if manifest is not None:
            found[path.stem] = manifest
    return found


def write_manifest(out_dir: Path, manifest: Manifest) -> None:
    """Write a manifest atomically; the caller does this last."""
    write_text(manifest_path(out_dir, manifest.stage), manifest.model_dump_json(indent=2) + "\n")


def remove_manifest(out_dir: Path, stage: str) -> None:
    """Forget that ``stage`` completed (before its outputs are replaced)."""
    manifest_path(out_dir, stage).unlink(missing_ok=True)


def outputs_intact(out_dir: Path, manifest: Manifest) -> bool:
    """Whether every output listed in ``manifest`` exists with the recorded SHA-256."""
    for rel, sha in manifest.outputs.items():
        try:
            path = confine_output(out_dir, rel)
        except StageError:
            return False
        if path.is_symlink() or not path.is_file() or file_sha256(path) != sha:
            return False
    return True


def check_layout(out: Path, out_dir: Path) -> None:
    """Refuse an ``OUT/<name>/`` that is, or holds runner entries that are, links elsewhere.

    Everything the runner writes goes below ``out_dir``; a symbolic link
    planted as ``OUT/<name>``, ``.manifests``, ``.work``, ``.lock`` or
    ``config.yaml`` would send those writes (and ``clear_work``'s deletions)
    outside it.

    Raises:
        StageError: naming the entry.
    """
    if out_dir.is_symlink() or (out_dir.exists() and not is_inside(out_dir, out)):
        raise StageError(f"{out_dir} is a symbolic link: the runner writes only inside OUT")
    for name in RESERVED:
        if (out_dir / name).is_symlink():
            raise StageError(f"{out_dir / name} is a symbolic link: refusing to write through it")


@contextlib.contextmanager
def locked(out_dir: Path) -> Iterator[None]:
    """Hold an exclusive lock on ``OUT/<dataset>/`` for one job.

    Raises ``StageError`` at once when another job holds it (two datasets of the
    same name in one batch, or two runs into the same OUT).  The kernel drops
    the lock when its process dies, so a killed run never blocks the next one.
    """
    check_layout(out_dir.parent, out_dir)
    out_dir.mkdir(parents=True, exist_ok=True)
    with open(out_dir / LOCK_FILE, "a+b") as fh:
        try:
            fcntl.flock(fh.fileno(), fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError as exc:
            raise StageError(
                f"{out_dir}: another job is writing this folder "
                "(two datasets with the same name, or two runs into one OUT?)"
            ) from exc
        try:
            yield
        finally:
            fcntl.flock(fh.fileno(), fcntl.LOCK_UN)


def clear_work(out_dir: Path) -> None:
    """Remove the work folders left by killed runs (call while holding the lock)."""
    shutil.rmtree(out_dir / WORK_DIR, ignore_errors=True)


def new_work_dir(out_dir: Path, stage: str) -> Path:
    """A fresh private folder for one stage run, on the same file system as ``out_dir``."""
    parent = out_dir / WORK_DIR
    parent.mkdir(parents=True, exist_ok=True)
    return Path(tempfile.mkdtemp(prefix=f"{stage}-", dir=parent))


def _work_files(work_dir: Path) -> list[str]:
    files = []
    for dirpath, dirnames, filenames in os.walk(work_dir):
        dirnames.sort()
        for name in sorted(filenames):
            files.append((Path(dirpath) / name).relative_to(work_dir).as_posix())
    return files


def install_outputs(
    stage: str, work_dir: Path, out_dir: Path, previous: Manifest | None
) -> dict[str, str]:
    """Move a finished stage's files from ``work_dir`` into ``out_dir``; return their hashes.

    The stage's old manifest is removed first, each file is moved with
    ``os.replace`` (atomic on one file system), and outputs of the previous run
    that the new run no longer writes are deleted, so ``out_dir`` never mixes
    two runs of one stage under a manifest.

    Raises:
        StageError: the stage wrote a name reserved for the runner.
    """
    files = _work_files(work_dir)
    reserved = [f for f in files if f.split("/", 1)[0] in RESERVED]
    if reserved:
        raise StageError(f"wrote {reserved[0]}, a name reserved for the runner")
    hashes = {rel: file_sha256(work_dir / rel) for rel in files}
    targets = {rel: confine_output(out_dir, rel) for rel in files}
    stale = [] if previous is None else [r for r in previous.outputs if r not in hashes]
    stale_paths = [confine_output(out_dir, rel) for rel in stale]
    remove_manifest(out_dir, stage)
    for rel, target in targets.items():
        target.parent.mkdir(parents=True, exist_ok=True)
        if not is_inside(target.parent, out_dir):
            raise StageError(f"output folder of {rel} leads outside {out_dir}")
        umask_mode(work_dir / rel)
        os.replace(work_dir / rel, target)
    for path in stale_paths:
        if path.is_symlink() or path.is_file():
            path.unlink()
    shutil.rmtree(work_dir, ignore_errors=True)
    return hashes

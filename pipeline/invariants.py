"""The runner's invariants, checked before any job starts (docs/safety.md).

Each rule here protects a user's data from a mistake that used to cost it:

* ``OUT`` must be a folder that can be written (not a file, not below one, not
  on a read-only file system): else every job would fail alike, after work.
* ``OUT`` must not be, or lie inside, an input dataset, and no input dataset
  may be, or lie inside, ``OUT/<name>/``: outputs written into an input
  modify it (a calibration session named ``groundtruth`` run with ``--out``
  equal to the dataset overwrote its own ``groundtruth/calibration.yaml``).
* dataset names are unique in a batch: two datasets named alike would write
  the same ``OUT/<name>/``, one after the other with ``--workers 1``.
* ``--calibration`` is read and validated (a finite, rigid ``T_CL``) once.

Names are learnt by opening each dataset with the job's opener (the small
files only); a dataset that cannot be opened is left to its job, which
reports it as failed while the others run.
"""

from __future__ import annotations

import errno
import os
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from hybridnav.datasets.calibration_file import read_calibration
from hybridnav.datasets.confine import is_inside, overlap
from hybridnav.datasets.errors import ConfigError, InputError
from hybridnav.datasets.limits import name_problem, printable

Opener = Callable[[Path], object]
"""Opens a dataset (``path -> Dataset``); only its ``name`` is used here."""


@dataclass(frozen=True)
class NamedDataset:
    """A dataset of the batch and the name it writes ``OUT/<name>/`` under."""

    path: Path
    name: str


def check_out(out: Path) -> None:
    """Refuse an OUT that is a file, lies below a file, or cannot be written.

    Raises:
        ConfigError: naming ``--out`` and the problem.
    """
    if out.exists() and not out.is_dir():
        raise ConfigError(out, "--out is a file, not a folder")
    existing = out
    while not existing.exists():
        if existing.parent == existing:
            break
        existing = existing.parent
    if not existing.is_dir():
        raise ConfigError(out, f"--out lies below {existing}, which is a file")
    if not os.access(existing, os.W_OK | os.X_OK):
        try:
            read_only = bool(os.statvfs(existing).f_flag & os.ST_RDONLY)
        except OSError:
            read_only = False
        why = "is on a read-only file system" if read_only else "cannot be written (permissions)"
        raise ConfigError(out, f"--out: {existing} {why}")


def check_out_overlap(out: Path, datasets: Sequence[Path]) -> None:
    """Refuse an OUT that is, or lies inside, one of the input datasets.

    Raises:
        ConfigError: naming the dataset.
    """
    for path in datasets:
        if is_inside(out, path):
            raise ConfigError(
                out, f"--out is inside the input dataset {path}: inputs are never modified"
            )


def named_datasets(datasets: Sequence[Path], opener: Opener) -> list[NamedDataset]:
    """The datasets that open, with their names (the others are left to their jobs)."""
    named = []
    for path in datasets:
        try:
            ds = opener(path)
        except Exception:
            # Bad input or a bug: the dataset's own job reports it, the others run.
            continue
        name = getattr(ds, "name", None)
        if isinstance(name, str) and name_problem(name) is None:
            named.append(NamedDataset(path, name))
    return named


def check_names(out: Path, named: Sequence[NamedDataset], datasets: Sequence[Path]) -> None:
    """Refuse two datasets of one name, and an ``OUT/<name>/`` overlapping any input.

    Raises:
        ConfigError: naming both datasets, or the dataset and the folder.
    """
    first: dict[str, Path] = {}
    for item in named:
        if item.name in first:
            raise ConfigError(
                item.path,
                f"dataset name '{printable(item.name, 60)}' is also that of {first[item.name]}: "
                f"both would write {out / item.name} (rename one in its dataset.yaml)",
            )
        first[item.name] = item.path
        target = out / item.name
        for path in datasets:
            if overlap(target, path):
                raise ConfigError(
                    path,
                    f"{target}, where dataset {item.path} writes, overlaps this input dataset: "
                    "inputs are never modified",
                )


def check_calibration(path: Path) -> None:
    """Read ``--calibration`` once: a missing file or a ``T_CL`` that is not a finite rigid
    transform fails here, before any dataset is processed.

    Raises:
        ConfigError: naming the file, the key and the problem.
    """
    if not path.is_file():
        raise ConfigError(path, "calibration file not found")
    try:
        read_calibration(path)
    except InputError as exc:
        raise ConfigError(exc.path, f"--calibration: {exc.problem}", exc.record) from exc


def io_problem(exc: OSError) -> str:
    """One line for an operating-system error while writing OUT (disk full, read-only)."""
    reasons = {
        errno.ENOSPC: "no space left on the device",
        errno.EDQUOT: "disk quota exceeded",
        errno.EROFS: "read-only file system",
        errno.EACCES: "permission denied",
    }
    reason = reasons.get(exc.errno or 0, exc.strerror or type(exc).__name__)
    where = f" writing {exc.filename}" if exc.filename else ""
    return f"{reason}{where}; earlier outputs are left as they were"

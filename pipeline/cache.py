"""Cache keys: what a stage's outputs depend on, reduced to one SHA-256.

A stage's key hashes its name, the digest of its code (``pipeline.code_digest``:
the package version and the source of every module the stage can run) and its
inputs: the canonical JSON
of its config section, the dataset's fingerprint, the ``--calibration`` file's
content hash and the keys of the stages it needs.  Equal keys mean equal
outputs (stages are pure), so a manifest with the same key lets the runner
skip the stage.

The dataset fingerprint hashes the *content* of every file up to
``SMALL_FILE_BYTES`` (``dataset.yaml``, every ``sensor.yaml``, short CSVs)
and the *size and modification time* (``st_mtime_ns``) of larger files
(images, ``ranges.npy``, long IMU CSVs, bags).  Reading every image of an
hour-long session on each run would cost more than most stages; a larger
file whose content changes also changes its mtime, and a copied dataset
(new mtimes) is merely recomputed, never trusted wrongly.
"""

from __future__ import annotations

import hashlib
import json
import os
from collections.abc import Iterator, Mapping
from pathlib import Path
from typing import Any

from pydantic import BaseModel

SMALL_FILE_BYTES = 64 * 1024
"""Files up to this size enter the dataset fingerprint by content, larger ones by size+mtime."""

_CHUNK = 1 << 20


def file_sha256(path: Path) -> str:
    """SHA-256 hex digest of a file's content, read in 1 MiB chunks."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        while chunk := fh.read(_CHUNK):
            digest.update(chunk)
    return digest.hexdigest()


def canonical_json(value: Any) -> str:
    """JSON with sorted keys and no whitespace: equal values give equal text."""
    return json.dumps(value, sort_keys=True, separators=(",", ":"), ensure_ascii=True)


def _paths(value: Any) -> Iterator[Path]:
    if isinstance(value, Path):
        yield value
    elif isinstance(value, dict):
        for v in value.values():
            yield from _paths(v)
    elif isinstance(value, list | tuple):
        for v in value:
            yield from _paths(v)


def config_hash(section: BaseModel) -> str:
    """Hash of one stage's config section: its canonical JSON, defaults included.

    Files that the section names (``Path`` fields: an extrinsics YAML, a topic
    mapping) enter by their content, so editing such a file invalidates the stage
    just as editing the config does.
    """
    files = {
        str(p): file_sha256(p) for p in _paths(section.model_dump(mode="python")) if p.is_file()
    }
    text = canonical_json({"config": section.model_dump(mode="json"), "files": files})
    return hashlib.sha256(text.encode()).hexdigest()


def stage_key(name: str, code: str, inputs: Mapping[str, str]) -> str:
    """The cache key of a stage run: name, code digest and every input hash."""
    text = canonical_json({"stage": name, "code": code, "inputs": dict(inputs)})
    return hashlib.sha256(text.encode()).hexdigest()


def _walk(root: Path, exclude: Path | None) -> Iterator[Path]:
    """Every regular file under ``root`` (sorted, symlinks followed), except under ``exclude``."""
    for dirpath, dirnames, filenames in os.walk(root, followlinks=True):
        here = Path(dirpath)
        dirnames[:] = sorted(d for d in dirnames if exclude is None or here / d != exclude)
        for name in sorted(filenames):
            yield here / name


def dataset_fingerprint(path: Path, exclude: Path | None = None) -> str:
    """Fingerprint of a dataset folder or file (a bag), as described in the module docstring.

    Args:
        path: the dataset folder, or a single-file dataset (ROS 1 bag, MCAP).
        exclude: a folder inside ``path`` to leave out, such as an output folder
            a user placed inside the dataset (otherwise every run would change it).
    """
    path = path.resolve()
    exclude = exclude.resolve() if exclude is not None else None
    files = [path] if path.is_file() else list(_walk(path, exclude))
    digest = hashlib.sha256()
    for file in files:
        rel = file.name if file == path else file.relative_to(path).as_posix()
        st = file.stat()
        if st.st_size <= SMALL_FILE_BYTES:
            entry = f"{rel}\tsha256:{file_sha256(file)}"
        else:
            entry = f"{rel}\tstat:{st.st_size}:{st.st_mtime_ns}"
        digest.update(entry.encode("utf-8", "surrogateescape") + b"\n")
    return digest.hexdigest()

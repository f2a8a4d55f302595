"""Benchmark figures as data: one JSON result file per benchmark.

Every benchmark ends with ``write_result(name, figures, config)``, which writes
``benchmarks/results/<name>.json``:

```
{"name": ..., "commit": "<git HEAD when the run started>", "dirty": false,
 "date": "<ISO 8601, UTC>",
 "machine": {"cpu_model": ..., "cores": 2, "memory_gb": 7.8, "load_average": 3.1},
 "config_digest": "<sha256 of the canonical JSON of config>", "config": {...},
 "figures": {...}}
```

The README's results table and the tables in ``docs/`` are generated from these
files by ``python -m hybridnav.benchmarks.tables``, so a figure is measured once
and copied by no one.  The commit and the machine are recorded because a figure
means nothing without them: on a shared 2-core machine absolute times move by a
third between two runs minutes apart, ratios within one run do not.
"""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import math
import os
import subprocess
from collections.abc import Mapping
from pathlib import Path
from typing import Any

RESULTS_DIR = Path(__file__).resolve().parent / "results"
"""Where result files live (committed with the code that measured them)."""
REPO_ROOT = Path(__file__).resolve().parents[1]


def _git(*args: str) -> str | None:
    try:
        proc = subprocess.run(
            ["git", *args], cwd=REPO_ROOT, capture_output=True, text=True, check=True
        )
    except (OSError, subprocess.CalledProcessError):
        return None
    return proc.stdout.strip()


def commit() -> tuple[str | None, bool]:
    """The checked-out commit and whether the working tree differs from it (outside
    ``benchmarks/results/``, which a benchmark run itself changes)."""
    head = _git("rev-parse", "HEAD")
    status = _git("status", "--porcelain", "--", ".", ":(exclude)benchmarks/results")
    return head, bool(status)


def _cpu_model() -> str | None:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return None


def _memory_gb() -> float | None:
    try:
        for line in Path("/proc/meminfo").read_text().splitlines():
            if line.startswith("MemTotal:"):
                return round(int(line.split()[1]) / 1024.0**2, 1)
    except (OSError, ValueError, IndexError):
        pass
    return None


STARTED = commit()
"""The commit and dirtiness when the benchmark imported this module, i.e. of the code it
runs: a run takes minutes to hours, and the tree may move meanwhile."""


def machine() -> dict[str, Any]:
    """CPU model, core count, memory and the load average when the result was written."""
    return {
        "cpu_model": _cpu_model(),
        "cores": os.cpu_count(),
        "memory_gb": _memory_gb(),
        "load_average": round(os.getloadavg()[0], 2),
    }


def _plain(value: Any) -> Any:
    """``value`` as plain JSON: numpy scalars and arrays to Python numbers and lists,
    tuples to lists, NaN and infinities to ``None`` (JSON has neither)."""
    if isinstance(value, Mapping):
        return {str(k): _plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_plain(v) for v in value]
    if hasattr(value, "tolist"):  # numpy scalar or array
        return _plain(value.tolist())
    if isinstance(value, float) and not math.isfinite(value):
        return None
    if isinstance(value, Path):
        return str(value)
    return value


def config_digest(config: Mapping[str, Any]) -> str:
    """SHA-256 of the canonical JSON (sorted keys) of a benchmark's configuration."""
    text = json.dumps(_plain(config), sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(text.encode()).hexdigest()


def write_result(
    name: str,
    figures: Mapping[str, Any],
    config: Mapping[str, Any],
    results_dir: Path = RESULTS_DIR,
) -> Path:
    """Write ``<results_dir>/<name>.json`` atomically and return its path.

    Args:
        name: the benchmark's name (``bench_calibrate``); one file per name, the
            last run wins (the history is git's).
        figures: what the benchmark measured, nested mappings of numbers and strings.
        config: everything that chose what was measured (options, seeds, durations),
            so that two result files can be told comparable or not by their digest.
    """
    head, dirty = STARTED
    record: dict[str, Any] = {
        "name": name,
        "commit": head,
        "dirty": dirty,
        "date": dt.datetime.now(dt.UTC).replace(microsecond=0).isoformat(),
        "machine": machine(),
        "config_digest": config_digest(config),
        "config": _plain(config),
        "figures": _plain(figures),
    }
    at_end = commit()
    if at_end != STARTED:
        record["commit_at_end"] = {"commit": at_end[0], "dirty": at_end[1]}
    results_dir.mkdir(parents=True, exist_ok=True)
    path = results_dir / f"{name}.json"
    tmp = path.with_name(f".{path.name}.tmp")
    tmp.write_text(json.dumps(record, indent=2, ensure_ascii=False) + "\n", encoding="utf-8")
    os.replace(tmp, path)
    return path


def read_result(name: str, results_dir: Path = RESULTS_DIR) -> dict[str, Any] | None:
    """The result file of benchmark ``name``, or ``None`` when it was never run."""
    path = results_dir / f"{name}.json"
    if not path.is_file():
        return None
    return json.loads(path.read_text(encoding="utf-8"))

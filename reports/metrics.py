"""``metrics.json``: every figure of the report, gathered from the stages' outputs.

Each stage writes its own ``<stage>_metrics.json``; this module merges them with
``inspect.json``, the cost recorded in every manifest and the report's own
evaluations (trajectory accuracy with evo, calibration errors against the truth)
into one plain-JSON document (docs/interfaces.md: ``dataset``, ``inspect``,
``calibration``, ``fusion``, ``map``, ``cost``; plus ``trajectory``, the
evaluation the report's figures show).
"""

from __future__ import annotations

import json
import math
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.pipeline.errors import StageError
from hybridnav.pipeline.registry import STAGES
from hybridnav.pipeline.workspace import read_manifests


def read_json(path: Path) -> Any:
    """A stage's JSON output, ``None`` when the stage did not run; a broken file is an error."""
    if not path.is_file():
        return None
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as exc:
        raise StageError(f"{path}: not valid JSON ({exc})") from exc


def plain(value: Any) -> Any:
    """``value`` with NaN/inf turned into ``None`` and tuples into lists (strict JSON)."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {str(k): plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [plain(v) for v in value]
    if isinstance(value, np.generic):
        return plain(value.item())
    return value


def dumps(metrics: dict[str, Any]) -> str:
    """The JSON text of ``metrics.json`` (indented, stable key order as built, no NaN)."""
    return json.dumps(plain(metrics), indent=2, allow_nan=False) + "\n"


def cost_table(out_dir: Path) -> dict[str, dict[str, float | None]]:
    """Wall and CPU time, peak memory and time over real time of every stage that ran.

    Read from the manifests the runner wrote, in run order; the report stage's own cost is
    not known while it runs (its manifest is written after it), so it appears only when a
    later report reads an earlier run's report manifest.
    """
    table: dict[str, dict[str, float | None]] = {}
    manifests = read_manifests(out_dir)
    order = [s for s in STAGES if s in manifests] + sorted(set(manifests) - set(STAGES))
    for stage in order:
        manifest = manifests[stage]
        duration = manifest.data_duration_s
        cost = manifest.cost
        table[stage] = {
            "wall_s": cost.wall_s,
            "cpu_s": cost.cpu_s,
            "peak_rss_mb": cost.peak_rss_mb,
            "data_duration_s": duration,
            "time_over_real_time": cost.wall_s / duration if duration else None,
        }
    return table


def stage_notes(out_dir: Path) -> dict[str, list[str]]:
    """Notes (warnings, skipped counts) every stage left in its manifest."""
    return {stage: list(m.notes) for stage, m in read_manifests(out_dir).items() if m.notes}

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
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.datasets.errors import StageError
from hybridnav.stages.contract import StageRecord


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


def cost_table(records: Sequence[StageRecord]) -> dict[str, dict[str, float | None]]:
    """Wall and CPU time, peak memory and time over real time of every stage before the report.

    From the runner's records of this job (``StageContext.earlier``), in run order; the
    report stage's own cost is not known while it runs.
    """
    table: dict[str, dict[str, float | None]] = {}
    for record in records:
        duration = record.data_duration_s
        table[record.stage] = {
            "wall_s": record.wall_s,
            "cpu_s": record.cpu_s,
            "peak_rss_mb": record.peak_rss_mb,
            "data_duration_s": duration,
            "time_over_real_time": record.wall_s / duration if duration else None,
        }
    return table


def stage_notes(records: Sequence[StageRecord]) -> dict[str, list[str]]:
    """Notes (warnings, skipped counts) every earlier stage of the job left."""
    return {r.stage: list(r.notes) for r in records if r.notes}

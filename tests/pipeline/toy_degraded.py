"""A toy stage whose result it does not trust (imported by name, like ``toy_stages``)."""

from __future__ import annotations

from hybridnav.stages.contract import Stage, StageContext, degraded_note
from toy_stages import CountConfig


def _doubtful(ctx: StageContext) -> None:
    (ctx.work_dir / "doubt.txt").write_text("written, but not to be trusted\n")
    ctx.notes.append("an ordinary note")
    ctx.notes.append(degraded_note("doubtful: the estimate diverged"))


DOUBTFUL = Stage("doubtful", ("navigation",), ("count",), ("doubt.txt",), _doubtful, CountConfig)
REGISTRY = {"count": "toy_stages:COUNT", "doubtful": "toy_degraded:DOUBTFUL"}

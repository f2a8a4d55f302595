"""Which stages exist: an explicit, ordered dict of ``"module:ATTRIBUTE"`` strings.

Stage modules import heavy libraries (gtsam, open3d, rerun), so they are
imported only when a run needs them, never by ``hybridnav --help``.  Strings
rather than objects also let a job be shipped to another process or a dask
worker as plain data.  The order is the run order: every stage comes after
the stages it needs.
"""

from __future__ import annotations

import importlib
from collections.abc import Iterable, Mapping
from typing import Any

from hybridnav.datasets.errors import StageError
from hybridnav.stages.contract import Stage

Registry = Mapping[str, str]
"""Stage name -> ``"module:ATTRIBUTE"`` of its ``Stage``, in run order."""

STAGES: dict[str, str] = {
    "ingest": "hybridnav.stages.ingest:STAGE",
    "calibrate": "hybridnav.stages.calibrate:STAGE",
    "fuse": "hybridnav.stages.fuse:STAGE",
    "map": "hybridnav.stages.map:STAGE",
    "report": "hybridnav.reports.stage:STAGE",
}


def load_object(spec: str) -> Any:
    """Import ``"package.module:ATTRIBUTE"`` and return the attribute.

    Raises:
        StageError: the module itself does not exist, or has no such attribute.  An
            import error *inside* the module (a missing dependency) propagates
            unchanged: it is a broken installation, not a missing stage.
    """
    module_name, _, attribute = spec.partition(":")
    try:
        module = importlib.import_module(module_name)
    except ModuleNotFoundError as exc:
        if exc.name is not None and f"{module_name}.".startswith(f"{exc.name}."):
            raise StageError(f"{spec}: module {module_name} not found") from exc
        raise
    try:
        return getattr(module, attribute)
    except AttributeError as exc:
        raise StageError(f"{spec}: module {module_name} has no {attribute}") from exc


def load_stage(name: str, registry: Registry = STAGES) -> Stage:
    """The ``Stage`` registered as ``name``, checked to be one and to carry that name."""
    if name not in registry:
        raise StageError(f"no stage {name!r} (known: {', '.join(registry)})")
    stage = load_object(registry[name])
    if not isinstance(stage, Stage) or stage.name != name:
        raise StageError(f"{registry[name]} is not the Stage {name!r}")
    return stage


def load_stages(names: Iterable[str], registry: Registry = STAGES) -> dict[str, Stage]:
    """The stages ``names`` and every stage they need (recursively), in registry order.

    Only these modules are imported, so a run of ``--stages ingest`` neither
    pays for nor depends on the modules of later stages.
    """
    loaded: dict[str, Stage] = {}
    todo = list(names)
    while todo:
        name = todo.pop()
        if name not in loaded:
            loaded[name] = load_stage(name, registry)
            todo.extend(loaded[name].needs)
    return {name: loaded[name] for name in registry if name in loaded}

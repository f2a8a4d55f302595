"""Which stages a job runs, in which order, and what each one's cache key depends on.

``--stages`` names the stages a user wants; every stage they need is added
(recursively), so a user never has to list ``ingest``: a need whose cached
outputs are still valid costs only a hash check, one that is missing or
stale is run first.  Stages that do not apply to the dataset's kind (``fuse``
on a calibration session) are left out, and so are needs of that kind: the
report of a calibration session needs ``calibrate`` but not ``fuse``.
"""

from __future__ import annotations

from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass

from hybridnav.datasets.errors import ConfigError, StageError
from hybridnav.stages.contract import Stage


@dataclass(frozen=True)
class Plan:
    """The stages of one job.

    Attributes:
        stages: the stages to run or reuse, in registry order.
        needs: for each of them, the needs that apply to this dataset's kind.
        not_applicable: selected stages left out because of the dataset's kind.
    """

    stages: tuple[Stage, ...]
    needs: dict[str, tuple[str, ...]]
    not_applicable: tuple[str, ...]


def check_selection(selected: Sequence[str] | None, registry: Sequence[str]) -> None:
    """Reject a ``--stages`` list naming a stage that is not registered."""
    for name in selected or ():
        if name not in registry:
            raise ConfigError("--stages", f"no stage {name!r} (known: {', '.join(registry)})")


def stages_to_load(
    selected: Sequence[str] | None, sections: Iterable[str], registry: Sequence[str]
) -> list[str]:
    """The stages whose modules a run imports: those selected (all by default) and
    those the config file has a section for (so that every section is validated);
    ``registry.load_stages`` adds their needs."""
    names = list(registry) if selected is None else list(selected)
    return names + [s for s in sections if s not in names]


def make_plan(stages: Mapping[str, Stage], selected: Sequence[str] | None, kind: str) -> Plan:
    """The plan for a dataset of ``kind``.

    Args:
        stages: the loaded stages (with every stage they need), in run order.
        selected: stage names from ``--stages``, or ``None`` for every stage.
        kind: ``calibration`` or ``navigation``.

    Raises:
        StageError: a stage needs one that comes later in the registry (a wrong
            registry order).
    """
    order = list(stages)

    def applies(name: str) -> bool:
        return kind in stages[name].kinds

    def needs_of(name: str) -> tuple[str, ...]:
        late = [n for n in stages[name].needs if order.index(n) > order.index(name)]
        if late:
            raise StageError(f"stage {name} needs {', '.join(late)}, registered after it")
        return tuple(n for n in stages[name].needs if applies(n))

    wanted = order if selected is None else [n for n in order if n in set(selected)]
    chosen: set[str] = set()
    todo = [n for n in wanted if applies(n)]
    while todo:
        name = todo.pop()
        if name not in chosen:
            chosen.add(name)
            todo.extend(needs_of(name))
    planned = tuple(stages[n] for n in order if n in chosen)
    return Plan(
        stages=planned,
        needs={s.name: needs_of(s.name) for s in planned},
        not_applicable=tuple(n for n in wanted if not applies(n)) if selected is not None else (),
    )

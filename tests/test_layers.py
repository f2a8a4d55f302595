"""The import direction between the packages, checked on the source (docs/development.md).

``datasets`` (formats, readers, writers, geometry, errors) is at the bottom; the
simulator (``datasets.simulate``) sits above it and is used only by the CLI, the
benchmarks and the tests; then ``stages``, ``reports``, and ``pipeline`` (runner,
config, CLI) on top, with ``benchmarks`` beside it.  A module may import its own
layer and the layers below, never one above: so a reader can be reused without the
runner, and the estimators cannot reach into the simulator they are checked on.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

RANK = {
    "datasets": 0,
    "datasets.simulate": 1,
    "stages": 2,
    "reports": 3,
    "pipeline": 4,
    "benchmarks": 5,
}
"""Layer of every package; ``benchmarks`` is tooling above everything."""

SIMULATOR_USERS = {"pipeline.cli_demo", "pipeline.cli_simulate", "benchmarks"}
"""Modules of the upper layers that may import the simulator: the commands that run it."""


def layer_of(module: str) -> str:
    """The layer of a dotted module name below ``hybridnav`` (e.g. ``stages.fuse.imu``)."""
    if module == "datasets.simulate" or module.startswith("datasets.simulate."):
        return "datasets.simulate"
    return module.split(".", 1)[0]


def imports_of(path: Path) -> list[tuple[int, str]]:
    """``(line, module)`` of every ``hybridnav.*`` import of a file, ``hybridnav.`` cut off."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"), str(path))):
        names: list[str] = []
        if isinstance(node, ast.Import):
            names = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            names = [node.module]
        found += [
            (node.lineno, n[len("hybridnav.") :]) for n in names if n.startswith("hybridnav.")
        ]
    return found


def violations(root: Path = ROOT) -> list[str]:
    """Every import in the package sources that points to a higher layer, as ``file:line: why``."""
    out = []
    for top in ("datasets", "stages", "reports", "pipeline", "benchmarks"):
        for path in sorted((root / top).rglob("*.py")):
            module = ".".join(path.relative_to(root).with_suffix("").parts)
            here = layer_of(module)
            for line, target in imports_of(path):
                there = layer_of(target)
                if there not in RANK:
                    continue
                allowed = RANK[there] <= RANK[here]
                if there == "datasets.simulate" and here != "datasets.simulate":
                    allowed = any(
                        module == user or module.startswith(f"{user}.") for user in SIMULATOR_USERS
                    )
                if not allowed:
                    rel = path.relative_to(root)
                    out.append(f"{rel}:{line}: {here} imports {target} ({there})")
    return out


def test_every_import_points_down() -> None:
    """No module imports a layer above its own (the list names each offending line)."""
    assert violations() == []


@pytest.mark.parametrize(
    ("folder", "source"),
    [
        ("datasets", "from hybridnav.pipeline.runner import run_job\n"),
        ("stages", "import hybridnav.reports.stage\n"),
        ("stages/fuse", "from hybridnav.datasets.simulate.navigation import simulate_navigation\n"),
        ("reports", "from hybridnav.pipeline.cli import main\n"),
    ],
)
def test_a_forbidden_import_is_found(tmp_path: Path, folder: str, source: str) -> None:
    """The check itself fails on a tree where one module imports upward."""
    for top in ("datasets", "stages", "reports", "pipeline", "benchmarks"):
        (tmp_path / top).mkdir()
    (tmp_path / folder).mkdir(parents=True, exist_ok=True)
    (tmp_path / folder / "bad.py").write_text(source, encoding="utf-8")
    (tmp_path / "pipeline" / "fine.py").write_text(
        "from hybridnav.stages.fuse.metrics import evaluate\n", encoding="utf-8"
    )
    found = violations(tmp_path)
    assert len(found) == 1 and found[0].startswith(f"{folder}/bad.py:1:")

"""The cache knows the code: editing a stage's source reruns it and what follows, nothing else.

The package is copied into a temporary folder and put first on ``PYTHONPATH`` of a
child process, which runs the real runner with the real ingest stage followed by a
small stage written into the copy (``stages/tail.py``, which needs ingest).  Editing a
file of the copy is then exactly what an upgrade does to an installed package.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path

from hybridnav.pipeline.code_digest import module_closure

REPO = Path(__file__).resolve().parents[2]

TAIL = '''"""A stage after ingest, for the code-digest test."""
from hybridnav.stages.contract import Stage, StageContext
from hybridnav.stages.ingest import IngestConfig


def _run(ctx: StageContext) -> None:
    (ctx.work_dir / "tail.txt").write_text(ctx.dataset.name)


STAGE = Stage("tail", ("navigation",), ("ingest",), ("tail.txt",), _run, IngestConfig)
'''

RUN = """
import json, sys
from pathlib import Path
from hybridnav.pipeline.batch import prepare_jobs
from hybridnav.pipeline.runner import run_job
registry = {"ingest": "hybridnav.stages.ingest:STAGE", "tail": "hybridnav.stages.tail:STAGE"}
spec = prepare_jobs([Path(sys.argv[1])], Path(sys.argv[2]), registry=registry)[0]
result = run_job(spec)
assert result.ok, result.error
print(json.dumps({s.stage: s.status for s in result.stages}))
"""


def _copy_package(root: Path) -> Path:
    """A copy of the four source folders as ``root/hybridnav/<folder>``, plus the tail stage."""
    for folder in ("datasets", "stages", "reports", "pipeline"):
        shutil.copytree(
            REPO / folder,
            root / "hybridnav" / folder,
            ignore=shutil.ignore_patterns("__pycache__"),
        )
    (root / "hybridnav" / "stages" / "tail.py").write_text(TAIL, encoding="utf-8")
    return root


def _run(copy: Path, dataset: Path, out: Path) -> dict[str, str]:
    env = {**os.environ, "PYTHONPATH": str(copy)}
    done = subprocess.run(
        [sys.executable, "-c", RUN, str(dataset), str(out)],
        capture_output=True,
        text=True,
        env=env,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def _touch_source(path: Path) -> None:
    path.write_text(path.read_text(encoding="utf-8") + "\n# edited\n", encoding="utf-8")


def test_editing_a_stage_source_reruns_it_and_what_follows(make_dataset, tmp_path):
    dataset = make_dataset("nav")
    copy = _copy_package(tmp_path / "site")
    out = tmp_path / "out"
    assert _run(copy, dataset, out) == {"ingest": "run", "tail": "run"}
    assert _run(copy, dataset, out) == {"ingest": "cached", "tail": "cached"}
    _touch_source(copy / "hybridnav" / "stages" / "tail.py")
    assert _run(copy, dataset, out) == {"ingest": "cached", "tail": "run"}
    _touch_source(copy / "hybridnav" / "stages" / "ingest.py")
    assert _run(copy, dataset, out) == {"ingest": "run", "tail": "run"}
    # A module both reach (the readers; tail through ingest) reruns both; one neither reaches,
    # neither.
    _touch_source(copy / "hybridnav" / "datasets" / "csvio.py")
    assert _run(copy, dataset, out) == {"ingest": "run", "tail": "run"}
    _touch_source(copy / "hybridnav" / "reports" / "figures.py")
    assert _run(copy, dataset, out) == {"ingest": "cached", "tail": "cached"}


def test_the_closure_follows_imports_inside_functions():
    """The fuse stage imports its heavy modules lazily; they are part of its code all the same."""
    names = {name for name, _ in module_closure("hybridnav.stages.fuse.stage")}
    assert {"hybridnav.stages.fuse.estimator", "hybridnav.stages.fuse.imu"} <= names
    assert "hybridnav.datasets.errors" in names
    assert not any(name.startswith("hybridnav.reports") for name in names)

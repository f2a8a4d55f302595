"""The house around the code: a short README, links that resolve, tables that are generated.

The README is the user's page and reference lives in ``docs/`` (issue 20); these tests
keep it so.  A link to a missing file, a heading that was renamed under a ``#fragment``,
a results table typed by hand or left stale, a README that grows back into a log, or
a dated experiment log in a config docstring fails here, not in a reader's browser.
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
DOCS = sorted((ROOT / "docs").rglob("*.md"))
LINK = re.compile(r"(?<!!)\[[^\]]*\]\(([^)\s]+)\)|!\[[^\]]*\]\(([^)\s]+)\)")
FENCE = re.compile(r"^```.*?^```", re.S | re.M)
DATE = re.compile(r"\b20\d\d-\d\d-\d\d\b")
RESULTS_BLOCK = re.compile(r"<!-- results:(\w+):begin -->.*?<!-- results:\1:end -->", re.S)
CONFIG_MODULES = sorted(
    [
        *ROOT.glob("stages/*/config.py"),
        ROOT / "reports" / "config.py",
        ROOT / "pipeline" / "config.py",
    ]
)


def _slug(heading: str) -> str:
    """GitHub's anchor for a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def _anchors(path: Path) -> set[str]:
    text = FENCE.sub("", path.read_text(encoding="utf-8"))
    return {_slug(m.group(1)) for m in re.finditer(r"^#{1,6} (.+)$", text, re.M)}


def _links(path: Path) -> list[str]:
    text = FENCE.sub("", path.read_text(encoding="utf-8"))
    text = re.sub(r"`[^`\n]*`", "", text)  # code spans are not links
    return [a or b for a, b in LINK.findall(text)]


def test_readme_is_at_most_300_lines() -> None:
    lines = README.read_text(encoding="utf-8").count("\n")
    assert lines <= 300, f"README.md has {lines} lines; reference belongs in docs/"


def test_docs_exist() -> None:
    names = {p.relative_to(ROOT / "docs").as_posix() for p in DOCS}
    for name in ("index.md", "interfaces.md", "development.md", "formats.md", "fusion.md"):
        assert name in names
    assert any(n.startswith("decisions/") for n in names)


@pytest.mark.parametrize("path", [README, *DOCS], ids=lambda p: p.relative_to(ROOT).as_posix())
def test_every_relative_link_resolves(path: Path) -> None:
    broken = []
    for target in _links(path):
        if re.match(r"^[a-z][a-z0-9+.-]*:", target):  # https:, mailto:
            continue
        file_part, _, fragment = target.partition("#")
        dest = (path.parent / file_part).resolve() if file_part else path
        if not dest.exists():
            broken.append(f"{target}: no such file")
        elif fragment and dest.suffix == ".md" and fragment not in _anchors(dest):
            broken.append(f"{target}: no heading #{fragment} in {dest.name}")
    assert not broken, f"{path.relative_to(ROOT)}: " + "; ".join(broken)


def test_the_link_checker_sees_a_broken_link(tmp_path: Path) -> None:
    page = tmp_path / "page.md"
    page.write_text("# Title\n\nsee [there](missing.md), [here](#title), `[not](a-link.md)`\n")
    assert _links(page) == ["missing.md", "#title"]
    assert "title" in _anchors(page)
    assert _slug("## `inspect` report (`inspect.json`, `InspectReport`)"[3:]) == (
        "inspect-report-inspectjson-inspectreport"
    )


def test_no_file_cites_a_missing_interfaces_md() -> None:
    sources = [*ROOT.glob("*.md"), *DOCS]
    for package in ("datasets", "pipeline", "stages", "reports", "benchmarks", "tests"):
        sources += (ROOT / package).rglob("*.py")
    offenders = [
        p.relative_to(ROOT).as_posix()
        for p in sources
        if p.resolve() != Path(__file__).resolve() and "INTERFACES" in p.read_text(encoding="utf-8")
    ]
    assert not offenders, f"cite docs/interfaces.md instead: {offenders}"


def test_no_dated_log_in_readme_or_config_docstrings() -> None:
    # Generated results blocks carry the date of their measurement: data, not a log.
    text = RESULTS_BLOCK.sub("", README.read_text(encoding="utf-8"))
    assert not DATE.findall(text), DATE.findall(text)
    for module in CONFIG_MODULES:
        dates = DATE.findall(module.read_text(encoding="utf-8"))
        assert not dates, f"{module.relative_to(ROOT)}: dated log {dates}"
        assert "README" not in module.read_text(encoding="utf-8"), (
            f"{module.relative_to(ROOT)}: points at the README; cite a docs/decisions record"
        )


def test_results_tables_are_generated_from_the_result_files() -> None:
    proc = subprocess.run(
        [sys.executable, "-m", "hybridnav.benchmarks.tables", "--check"],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert proc.returncode == 0, (
        f"stale results tables (run python -m hybridnav.benchmarks.tables):\n{proc.stdout}"
        f"{proc.stderr}"
    )

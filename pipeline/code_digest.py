"""The digest of the code a stage runs: part of its cache key (docs/decisions/).

A hand-bumped version string is never bumped (it stayed ``"1"`` through 51 commits
to the fuse stage), so outputs computed by old code were silently reused after an
upgrade.  Instead the key hashes the source of every ``hybridnav`` module the
stage's function can reach: the module that defines it and, transitively, every
``hybridnav`` module it imports, including imports inside functions (read from the
source with ``ast``, so nothing is imported to find them).  Editing one file then
reruns exactly the stages whose code reaches it, and those after them (their keys
include their needs' keys); editing nothing reuses everything.  The installed
package version enters too, for code that is not Python source (a wheel's data).
"""

from __future__ import annotations

import ast
import hashlib
import importlib.util
from functools import cache
from importlib import metadata
from pathlib import Path

PACKAGE = "hybridnav"


def _source_file(module: str) -> Path | None:
    """The ``.py`` file of ``module`` (a package's ``__init__.py``), or ``None`` if it has none."""
    try:
        spec = importlib.util.find_spec(module)
    except (ImportError, ValueError):
        return None
    if spec is None or spec.origin is None or not spec.origin.endswith(".py"):
        return None
    return Path(spec.origin)


def _imported(tree: ast.AST, module: str, is_package: bool) -> set[str]:
    """Every ``hybridnav`` module named by an import anywhere in ``tree``."""
    base = module if is_package else module.rpartition(".")[0]
    found: set[str] = set()
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            found.update(a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                parts = base.split(".")
                parent = ".".join(parts[: len(parts) - node.level + 1])
                target = f"{parent}.{node.module}" if node.module else parent
            else:
                target = node.module or ""
            found.add(target)
            # ``from pkg import name`` may name a submodule: keep it if it is one.
            found.update(f"{target}.{a.name}" for a in node.names if a.name != "*")
    return {m for m in found if m == PACKAGE or m.startswith(f"{PACKAGE}.")}


@cache
def module_closure(module: str) -> tuple[tuple[str, Path], ...]:
    """``(module, file)`` of ``module`` and every ``hybridnav`` module it reaches, sorted.

    ``module`` itself may live outside ``hybridnav`` (a test's stage); only
    ``hybridnav`` modules are followed from it.
    """
    seen: dict[str, Path] = {}
    todo = [module]
    while todo:
        name = todo.pop()
        if name in seen:
            continue
        path = _source_file(name)
        if path is None:
            continue
        seen[name] = path
        # Importing a module runs its parent packages' ``__init__`` too.
        todo.extend(name[:i] for i, ch in enumerate(name) if ch == ".")
        tree = ast.parse(path.read_bytes(), str(path))
        todo.extend(_imported(tree, name, path.name == "__init__.py") - seen.keys())
    return tuple(sorted(seen.items()))


def package_version() -> str:
    """The installed ``hybridnav`` version (``"unknown"`` when run from an uninstalled tree)."""
    try:
        return metadata.version(PACKAGE)
    except metadata.PackageNotFoundError:
        return "unknown"


def code_digest(module: str) -> str:
    """SHA-256 over the package version and the source of ``module_closure(module)``."""
    digest = hashlib.sha256(f"{PACKAGE} {package_version()}\n".encode())
    for name, path in module_closure(module):
        digest.update(f"{name}\n".encode())
        digest.update(hashlib.sha256(path.read_bytes()).hexdigest().encode() + b"\n")
    return digest.hexdigest()

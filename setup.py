"""The package list of the one distribution ``hybridnav``, found rather than written down.

``pyproject.toml`` maps the four source folders to ``hybridnav.<folder>``
(``[tool.setuptools.package-dir]``); this file lists every package under them:
each folder itself and every sub-folder holding an ``__init__.py``.  A new
sub-package therefore ships without anyone editing a list, and a listed
package that does not exist (yet) cannot break the build.
``tests/test_packaging.py`` checks that every module lands in the wheel.
"""

from pathlib import Path

from setuptools import find_packages, setup

ROOT = Path(__file__).resolve().parent
FOLDERS = ("pipeline", "datasets", "stages", "reports", "benchmarks")

packages = []
for folder in FOLDERS:
    if (ROOT / folder).is_dir():
        packages.append(f"hybridnav.{folder}")
        found = find_packages(where=str(ROOT / folder), exclude=["*.__pycache__"])
        packages.extend(f"hybridnav.{folder}.{name}" for name in found)

setup(packages=packages)

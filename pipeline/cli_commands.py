"""Which command lives in which module: an explicit list, no discovery by parsing source.

Each module named here defines ``register(app)`` and keeps its heavy imports
inside its command functions, so that importing all of them (which every
``hybridnav`` call does) stays cheap and ``hybridnav --help`` is instant.
Add one line per command module.
"""

from __future__ import annotations

import importlib

import typer

COMMAND_MODULES: list[str] = [
    "hybridnav.pipeline.cli_run",
    "hybridnav.pipeline.cli_inspect",
    "hybridnav.pipeline.cli_simulate",
    "hybridnav.pipeline.cli_calibrate",
    "hybridnav.pipeline.cli_demo",
    "hybridnav.pipeline.cli_report",
    "hybridnav.pipeline.cli_eval",
]


def register(app: typer.Typer) -> None:
    """Add every command of every module in ``COMMAND_MODULES`` to ``app``."""
    for module_name in COMMAND_MODULES:
        importlib.import_module(module_name).register(app)

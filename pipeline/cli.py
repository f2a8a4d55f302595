"""The ``hybridnav`` command line.

This module only assembles the commands (each defined in a ``cli_*`` module
beside it, with its heavy imports inside the function so that ``--help`` is
instant) and turns library errors into one line and an exit code: library
code raises typed errors and never prints.
"""

from __future__ import annotations

import sys
from typing import Annotated

import typer
from hybridnav.datasets.errors import HybridnavError
from rich.console import Console

app = typer.Typer(
    name="hybridnav",
    help="Camera + 2D laser hybrid sensor: stand calibration, INS fusion, maps and reports.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
)

_stderr = Console(stderr=True, highlight=False, soft_wrap=True)


def _show_version(value: bool) -> None:
    if value:
        from importlib.metadata import version

        typer.echo(f"hybridnav {version('hybridnav')}")
        raise typer.Exit(0)


@app.callback()
def _root(
    version: Annotated[
        bool,
        typer.Option(
            "--version", help="Show the version and exit.", callback=_show_version, is_eager=True
        ),
    ] = False,
) -> None:
    """Camera + 2D laser hybrid sensor: stand calibration, INS fusion, maps and reports."""


def _register() -> None:
    """Attach every command module's commands to ``app``."""
    from hybridnav.pipeline import cli_commands

    cli_commands.register(app)


def main(argv: list[str] | None = None) -> int:
    """Entry point of the console script: run ``app`` and map errors to exit codes."""
    _register()
    try:
        code = app(args=argv, standalone_mode=False, prog_name="hybridnav")
    except HybridnavError as exc:
        _stderr.print(f"error: {exc}", markup=False)
        return exc.exit_code
    except KeyboardInterrupt:
        _stderr.print("interrupted", markup=False)
        return 130
    except typer.Exit as exc:
        return int(exc.exit_code or 0)
    except typer.Abort:
        _stderr.print("aborted", markup=False)
        return 1
    except typer.TyperException as exc:
        show = getattr(exc, "show", None)
        if show is None:
            raise
        show()
        return int(getattr(exc, "exit_code", 2))
    return code if isinstance(code, int) else 0


if __name__ == "__main__":
    sys.exit(main())

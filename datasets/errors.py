"""Typed errors raised by library code.

Library code never prints or exits: it raises one of these, and only the CLI
turns them into a single line and an exit code.  Every error about input data
names the file, the record and the problem, because that is what a user needs
to find and fix the input without reading a traceback.
"""

from __future__ import annotations

from pathlib import Path


class HybridnavError(Exception):
    """Base of every error that the CLI reports as one line with a non-zero exit."""

    exit_code: int = 1


class InputError(HybridnavError):
    """Bad input data: the message names the file, the record and the problem.

    Args:
        path: the file (or bag, or folder) at fault.
        problem: what is wrong, in words a user understands.
        record: where in the file (a line number, a row, a topic and message
            index); ``None`` when the whole file is at fault.
    """

    exit_code = 2

    def __init__(self, path: Path | str, problem: str, record: str | None = None) -> None:
        self.path = Path(path)
        self.problem = problem
        self.record = record
        # Paths, records and problems quote input text: escaped and bounded (docs/safety.md).
        # Imported here: ``hybridnav --help`` must not import the datasets package.
        from hybridnav.datasets.limits import printable

        shown = printable(str(self.path), 300)
        where = shown if record is None else f"{shown}: {printable(record, 120)}"
        super().__init__(f"{where}: {printable(problem)}")


class DatasetError(InputError):
    """A dataset (native folder or bag) that cannot be read as the contract says."""


class ConfigError(InputError):
    """A configuration file or command-line option that is not valid."""


class CalibrationError(HybridnavError):
    """Calibration could not give a trustworthy answer (too few valid views, ...)."""

    exit_code = 3


class FusionError(HybridnavError):
    """The factor graph could not be built or solved."""

    exit_code = 4


class StageError(HybridnavError):
    """A stage failed for a reason that is not bad input (a bug, a missing output)."""

    exit_code = 5

"""Strict, streaming reading of the native ``data.csv`` files.

A recorded CSV can be cut off mid-line, carry a row with a missing field, or
have timestamps out of order; each of these must be reported with the file
and the line, never silently repaired.  The file is read in blocks, so that
a one-hour IMU log never has to be in memory at once; each block's numbers
are parsed by numpy's C parser (``np.loadtxt``), and only when a block fails
is it walked line by line to name the exact line and problem.
"""

from __future__ import annotations

import io
import itertools
import re
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hybridnav.datasets.errors import DatasetError

BLOCK_LINES = 65536

_CONVERT_ERROR = re.compile(r"could not convert string (.*) to \w+ at row (\d+), column (\d+)")


@dataclass(frozen=True)
class CsvBlock:
    """Consecutive rows of a CSV: integer timestamps, the other columns and their line numbers."""

    t_ns: np.ndarray
    """int64, shape (n,)."""
    values: np.ndarray | list[str]
    """float64 (n, k) for numeric files, or the raw strings of the one text column."""
    first_line: int
    """1-based line number of the block's first row in the file."""


def read_csv_blocks(
    path: Path, n_columns: int, text_column: bool = False, block_lines: int = BLOCK_LINES
) -> Iterator[CsvBlock]:
    """Yield the rows of a native ``data.csv`` in blocks, checked as they are read.

    Args:
        path: the CSV file (UTF-8, an optional byte-order mark is accepted).
        n_columns: columns expected in every row, the timestamp included.
        text_column: the file is ``timestamp,text`` (camera ``filename``) rather
            than numbers.
        block_lines: at most this many rows per block.

    Raises:
        DatasetError: a missing, empty or non-UTF-8 file, a header that does not start
            with ``#`` or has the wrong number of columns, a row with the wrong number
            of fields, an empty line, a file cut off mid-line, a value that is not a
            number, a negative timestamp, or timestamps that are not strictly increasing.
    """
    if not path.is_file():
        raise DatasetError(path, "file not found")
    last_t: int | None = None
    with open(path, encoding="utf-8-sig", newline="") as fh:
        _read_header(fh, path, n_columns)
        line_no = 1
        while True:
            try:
                lines = list(itertools.islice(fh, block_lines))
            except UnicodeDecodeError as exc:
                raise DatasetError(path, "not UTF-8 text", f"after line {line_no}") from exc
            if not lines:
                return
            first = line_no + 1
            line_no += len(lines)
            if not lines[-1].endswith("\n"):
                where = f"line {line_no}"
                raise DatasetError(path, "file ends in the middle of a line (truncated?)", where)
            block = _parse(path, lines, first, n_columns, text_column)
            last_t = _check_order(path, block, last_t)
            yield block


def _read_header(fh: io.TextIOBase, path: Path, n_columns: int) -> None:
    try:
        header = fh.readline()
    except UnicodeDecodeError as exc:
        raise DatasetError(path, "not UTF-8 text", "line 1") from exc
    if header == "":
        raise DatasetError(path, "empty file (no header line)", "line 1")
    if not header.startswith("#"):
        raise DatasetError(path, "the header line must start with '#'", "line 1")
    n = header.count(",") + 1
    if n != n_columns:
        raise DatasetError(path, f"header has {n} columns, expected {n_columns}", "line 1")


def _line_problem(line: str, n_columns: int) -> str | None:
    """What is wrong with one line's shape (not its values), if anything."""
    if line.strip() == "":
        return "empty line"
    n = line.count(",") + 1
    if n != n_columns:
        return f"{n} fields, expected {n_columns}"
    return None


def _check_fields(path: Path, lines: list[str], first: int, n_columns: int) -> None:
    for i, line in enumerate(lines):
        problem = _line_problem(line, n_columns)
        if problem is not None:
            raise DatasetError(path, problem, f"line {first + i}")


def _parse(path: Path, lines: list[str], first: int, n_columns: int, text: bool) -> CsvBlock:
    text_block = "".join(lines)
    if text_block.count(",") != len(lines) * (n_columns - 1):
        _check_fields(path, lines, first, n_columns)
    if text:
        # Per line: the block's comma total can balance a line without a comma
        # against one with two (found by the fuzzer).
        _check_fields(path, lines, first, n_columns)
        return _parse_text(path, lines, first, n_columns)
    dtype = np.dtype([("t", "<i8"), ("v", "<f8", (n_columns - 1,))])
    try:
        table = np.loadtxt(
            io.StringIO(text_block), delimiter=",", dtype=dtype, ndmin=1, comments=None
        )
    except ValueError as exc:
        _check_fields(path, lines, first, n_columns)
        m = _CONVERT_ERROR.search(str(exc))
        if m is None:
            raise DatasetError(path, f"cannot parse ({exc})", f"lines {first}..") from exc
        line, column = first + int(m.group(2)), int(m.group(3))
        what = "timestamp" if column == 1 else "value"
        problem = f"{what} {m.group(1)} in column {column} is not {_kind(column)}"
        raise DatasetError(path, problem, f"line {line}") from exc
    if table.shape[0] != len(lines):
        _check_fields(path, lines, first, n_columns)
    return CsvBlock(table["t"].astype(np.int64), table["v"].reshape(-1, n_columns - 1), first)


def _kind(column: int) -> str:
    return "an integer (nanoseconds)" if column == 1 else "a number"


def _parse_text(path: Path, lines: list[str], first: int, n_columns: int) -> CsvBlock:
    t_strings, values = [], []
    for line in lines:
        t, v = line.rstrip("\r\n").split(",")
        t_strings.append(t)
        values.append(v.strip())
    t_ns = _parse_ints(path, t_strings, first)
    return CsvBlock(t_ns, values, first)


def _parse_ints(path: Path, strings: list[str], first: int) -> np.ndarray:
    out = np.empty(len(strings), dtype=np.int64)
    for i, s in enumerate(strings):
        try:
            out[i] = int(s)
        except (ValueError, OverflowError) as exc:
            raise DatasetError(
                path, f"timestamp {s.strip()!r} in column 1 is not {_kind(1)}", f"line {first + i}"
            ) from exc
    return out


def _check_order(path: Path, block: CsvBlock, last_t: int | None) -> int | None:
    t = block.t_ns
    if t.size == 0:
        return last_t
    negative = np.flatnonzero(t < 0)
    if negative.size:
        # A negative stamp made a 10 s session "54 years" long (issue 23): nanoseconds
        # since the epoch or since the recording's start are never negative.
        i = int(negative[0])
        raise DatasetError(
            path, f"negative timestamp ({int(t[i])} ns)", f"line {block.first_line + i}"
        )
    prev = np.concatenate([[last_t], t[:-1]]) if last_t is not None else None
    steps = np.diff(t) if prev is None else t - prev
    offset = 1 if prev is None else 0
    bad = np.flatnonzero(steps <= 0)
    if bad.size:
        i = int(bad[0]) + offset
        problem = "duplicate timestamp" if steps[bad[0]] == 0 else "timestamps not increasing"
        previous = int(t[i - 1]) if i > 0 else last_t
        raise DatasetError(
            path,
            f"{problem} ({int(t[i])} ns after {previous} ns)",
            f"line {block.first_line + i}",
        )
    return int(t[-1])

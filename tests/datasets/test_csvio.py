"""The strict CSV parser: exact round trips, precise errors, and nothing but DatasetError."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hybridnav.datasets.csvio import read_csv_blocks
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.native_writer import FLOAT_FORMAT
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

HEADER = "#timestamp [ns],a,b,c\n"

floats = st.floats(allow_nan=True, allow_infinity=True, width=64)
rows = st.lists(st.tuples(st.integers(1, 10**9), floats, floats, floats), min_size=0, max_size=60)


def _write(path: Path, text: str | bytes) -> Path:
    if isinstance(text, bytes):
        path.write_bytes(text)
    else:
        path.write_text(text, encoding="utf-8", newline="")
    return path


def _read(path: Path, n: int = 4, **kw) -> tuple[np.ndarray, np.ndarray]:
    t, v = [], []
    for block in read_csv_blocks(path, n, **kw):
        t.append(block.t_ns)
        v.append(np.asarray(block.values))
    if not t:
        return np.zeros(0, np.int64), np.zeros((0, n - 1))
    return np.concatenate(t), np.concatenate(v)


def _table(steps: list[tuple[int, float, float, float]]) -> tuple[np.ndarray, np.ndarray, str]:
    t = 1_700_000_000_000_000_000 + np.cumsum([s[0] for s in steps], dtype=np.int64)
    values = np.array([s[1:] for s in steps], dtype=float).reshape(-1, 3)
    body = "".join(
        f"{int(ti)}," + ",".join(FLOAT_FORMAT % x for x in row) + "\n"
        for ti, row in zip(t, values, strict=True)
    )
    return t, values, HEADER + body


@settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(steps=rows, block=st.integers(1, 70))
def test_random_valid_files_round_trip(tmp_path: Path, steps, block: int) -> None:
    t, values, text = _table(steps)
    path = _write(tmp_path / "data.csv", text)
    t_read, v_read = _read(path, block_lines=block)
    np.testing.assert_array_equal(t_read, t)
    np.testing.assert_array_equal(v_read, values)


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    steps=st.lists(
        st.tuples(st.integers(1, 10**9), floats, floats, floats), min_size=1, max_size=20
    ),
    cut=st.integers(0, 10**6),
    edit=st.sampled_from(["truncate", "insert", "delete", "replace", "swap"]),
    junk=st.binary(min_size=1, max_size=4),
)
def test_random_corruptions_give_dataset_error_only(
    tmp_path: Path, steps, cut: int, edit: str, junk: bytes
) -> None:
    _, _, text = _table(steps)
    raw = text.encode()
    i = cut % len(raw)
    if edit == "truncate":
        raw = raw[:i]
    elif edit == "insert":
        raw = raw[:i] + junk + raw[i:]
    elif edit == "delete":
        raw = raw[:i] + raw[i + len(junk) :]
    elif edit == "replace":
        raw = raw[:i] + junk + raw[i + len(junk) :]
    else:
        lines = raw.splitlines(keepends=True)
        if len(lines) > 2:
            k = 1 + i % (len(lines) - 2)
            lines[k], lines[k + 1] = lines[k + 1], lines[k]
        raw = b"".join(lines)
    path = _write(tmp_path / "data.csv", raw)
    try:
        t, _ = _read(path, block_lines=7)
    except DatasetError as exc:
        assert str(path) in str(exc)
        assert exc.problem
    else:
        assert np.all(np.diff(t) > 0)


def test_text_column(tmp_path: Path) -> None:
    path = _write(tmp_path / "data.csv", "#timestamp [ns],filename\n10,a.png\n20, b.png \n")
    blocks = list(read_csv_blocks(path, 2, text_column=True))
    assert blocks[0].t_ns.tolist() == [10, 20] and blocks[0].values == ["a.png", "b.png"]


def test_crlf_and_bom_accepted(tmp_path: Path) -> None:
    path = _write(tmp_path / "d.csv", b"\xef\xbb\xbf#t,a,b,c\r\n1,2,3,4\r\n2,5,6,7\r\n")
    t, v = _read(path)
    assert t.tolist() == [1, 2] and v[1].tolist() == [5, 6, 7]


def test_empty_body_is_empty(tmp_path: Path) -> None:
    assert _read(_write(tmp_path / "d.csv", HEADER))[0].size == 0


@pytest.mark.parametrize(
    ("text", "record", "problem"),
    [
        (HEADER + "1,2,3,4\n2,5,6", "line 3", "file ends in the middle of a line"),
        (HEADER + "1,2,3,4\n1,5,6,7\n", "line 3", "duplicate timestamp (1 ns after 1 ns)"),
        (HEADER + "5,2,3,4\n3,5,6,7\n", "line 3", "timestamps not increasing"),
        (HEADER + "1,2,3,4\n2,5,6\n", "line 3", "3 fields, expected 4"),
        (HEADER + "1,2,3,4\n\n2,5,6,7\n", "line 3", "empty line"),
        (HEADER + "1,2,x,4\n", "line 2", "value 'x' in column 3 is not a number"),
        (HEADER + "1.5,2,3,4\n", "line 2", "timestamp '1.5' in column 1 is not an integer"),
        (HEADER + "1,2,3,4\n2,2,3,4#c\n", "line 3", "is not a number"),
        ("", "line 1", "empty file"),
        ("t,a,b,c\n1,2,3,4\n", "line 1", "must start with '#'"),
        ("#t,a,b\n1,2,3\n", "line 1", "header has 3 columns, expected 4"),
        (b"#t,a,b,c\n1,2,3,\xff\n", None, "not UTF-8"),
    ],
)
def test_errors_name_line_and_problem(tmp_path: Path, text, record, problem) -> None:
    path = _write(tmp_path / "data.csv", text)
    with pytest.raises(DatasetError) as info:
        _read(path)
    assert info.value.path == path
    assert problem in info.value.problem
    if record is not None:
        assert info.value.record == record


def test_order_checked_across_blocks(tmp_path: Path) -> None:
    body = "".join(f"{t},0,0,0\n" for t in [1, 2, 3, 4, 4, 5])
    path = _write(tmp_path / "d.csv", HEADER + body)
    with pytest.raises(DatasetError, match="line 6: duplicate timestamp"):
        _read(path, block_lines=4)


def test_text_timestamp_error(tmp_path: Path) -> None:
    path = _write(tmp_path / "d.csv", "#t,f\n12,a.png\nabc,b.png\n")
    with pytest.raises(DatasetError, match="line 3: timestamp 'abc'"):
        list(read_csv_blocks(path, 2, text_column=True))


def test_missing_file(tmp_path: Path) -> None:
    with pytest.raises(DatasetError, match="file not found"):
        _read(tmp_path / "nope.csv")

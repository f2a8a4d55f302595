"""Safe YAML reading and writing, and the opencv-matrix style of Kalibr and EuRoC.

YAML is always loaded with ``yaml.safe_load``: a dataset is untrusted input.
Matrices are written ``{rows: R, cols: C, data: [row-major numbers]}`` as in
EuRoC's ``sensor.yaml``; nested lists (Kalibr's ``camchain.yaml``) are read too.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from hybridnav.pipeline.atomic import write_text
from hybridnav.pipeline.errors import DatasetError


class _OpenCVLoader(yaml.SafeLoader):
    """SafeLoader that also accepts OpenCV FileStorage's ``!!opencv-matrix`` tag."""


def _opencv_matrix(loader: yaml.SafeLoader, node: yaml.Node) -> dict[str, Any]:
    return loader.construct_mapping(node, deep=True)  # type: ignore[arg-type]


_OpenCVLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", _opencv_matrix)


def load_yaml(path: Path | str) -> Any:
    """Load a YAML file safely; every failure becomes a ``DatasetError`` naming the file."""
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "file not found")
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError as exc:
        raise DatasetError(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from exc
    if text.startswith("%YAML:1.0"):
        text = text.split("\n", 1)[1] if "\n" in text else ""
    try:
        return yaml.load(text, Loader=_OpenCVLoader)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc)
        raise DatasetError(path, f"invalid YAML: {problem}", where) from exc
    except ValueError as exc:
        # Scalars that look like dates but are not ("2001-02-30") fail in the constructor.
        raise DatasetError(path, f"invalid YAML value: {exc}") from exc
    except RecursionError as exc:
        raise DatasetError(path, "invalid YAML: nested too deeply") from exc


def dump_yaml(path: Path | str, data: Any) -> None:
    """Write ``data`` as block-style YAML, atomically, keeping key order; UTF-8 text ("·"
    as itself, not the escape "\\xB7"), since calibration warnings carry such characters."""
    text = yaml.safe_dump(
        to_plain(data), sort_keys=False, default_flow_style=None, allow_unicode=True
    )
    write_text(path, text)


def to_plain(value: Any) -> Any:
    """Turn numpy scalars and arrays inside ``value`` into plain Python for YAML or JSON."""
    if isinstance(value, dict):
        return {str(k): to_plain(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [to_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return to_plain(value.tolist())
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, Path):
        return str(value)
    return value


def matrix_to_yaml(M: np.ndarray) -> dict[str, Any]:
    """``{rows, cols, data}`` of a 2-D array, row major, as plain floats."""
    M = np.asarray(M, dtype=float)
    return {"rows": int(M.shape[0]), "cols": int(M.shape[1]), "data": [float(x) for x in M.ravel()]}


def matrix_from_yaml(value: Any, shape: tuple[int, int] | None = None) -> np.ndarray:
    """Parse an opencv-matrix mapping or a nested list into a float array.

    Raises:
        ValueError: when the value is not a matrix or has the wrong shape; the
            caller wraps it with the file and key it came from.
    """
    if isinstance(value, dict):
        missing = {"rows", "cols", "data"} - set(value)
        if missing:
            raise ValueError(f"matrix lacks {', '.join(sorted(missing))}")
        rows, cols, data = value["rows"], value["cols"], value["data"]
        if not isinstance(rows, int) or not isinstance(cols, int):
            raise ValueError("matrix rows and cols must be integers")
        if not isinstance(data, list) or len(data) != rows * cols:
            n = len(data) if isinstance(data, list) else "no"
            raise ValueError(f"matrix says {rows}x{cols} but has {n} numbers")
        M = _as_float_array(data).reshape(rows, cols)
    elif isinstance(value, list):
        M = _as_float_array(value)
        if M.ndim != 2:
            raise ValueError("matrix must be a list of rows")
    else:
        raise ValueError(f"expected a matrix, got {type(value).__name__}")
    if shape is not None and M.shape != shape:
        raise ValueError(f"expected a {shape[0]}x{shape[1]} matrix, got {M.shape[0]}x{M.shape[1]}")
    if not np.all(np.isfinite(M)):
        raise ValueError("matrix holds NaN or infinite numbers")
    return M


def _as_float_array(data: list[Any]) -> np.ndarray:
    try:
        return np.array(data, dtype=float)
    except (TypeError, ValueError) as exc:
        raise ValueError("matrix data must be numbers") from exc

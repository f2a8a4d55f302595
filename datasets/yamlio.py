"""Safe YAML reading and writing, and the opencv-matrix style of Kalibr and EuRoC.

YAML is always loaded with a safe loader: a dataset is untrusted input.  It is
also loaded bounded (``datasets.limits``): a file larger than ``MAX_YAML_BYTES``
is refused before it is read, and a document whose aliases would expand to
more than ``MAX_YAML_NODES`` nodes ("billion laughs") is refused after it is
composed (a graph of shared nodes, as small as the text) and before it is
constructed or validated, which is where the expansion would cost memory.
Matrices are written ``{rows: R, cols: C, data: [row-major numbers]}`` as in
EuRoC's ``sensor.yaml``; nested lists (Kalibr's ``camchain.yaml``) are read too.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import yaml
from hybridnav.datasets.atomic import write_text
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.limits import MAX_YAML_BYTES, MAX_YAML_NODES


class _OpenCVLoader(yaml.SafeLoader):
    """SafeLoader that also accepts OpenCV FileStorage's ``!!opencv-matrix`` tag."""


def _opencv_matrix(loader: yaml.SafeLoader, node: yaml.Node) -> dict[str, Any]:
    return loader.construct_mapping(node, deep=True)  # type: ignore[arg-type]


_OpenCVLoader.add_constructor("tag:yaml.org,2002:opencv-matrix", _opencv_matrix)


def read_text_limited(path: Path | str, max_bytes: int = MAX_YAML_BYTES) -> str:
    """The UTF-8 text of a small input file, refused when larger than ``max_bytes``.

    Raises:
        DatasetError: the file is missing, too large or not UTF-8.
    """
    path = Path(path)
    if not path.is_file():
        raise DatasetError(path, "file not found")
    try:
        with open(path, "rb") as fh:
            data = fh.read(max_bytes + 1)
    except OSError as exc:
        raise DatasetError(path, f"cannot be read ({exc.strerror})") from exc
    if len(data) > max_bytes:
        raise DatasetError(path, f"larger than {max_bytes} bytes, the limit for this file")
    try:
        return data.decode("utf-8")
    except UnicodeDecodeError as exc:
        raise DatasetError(path, f"not UTF-8 text ({exc.reason} at byte {exc.start})") from exc


def _expanded_nodes(root: yaml.Node, limit: int) -> int:
    """Nodes of the document once every alias is expanded, stopping past ``limit``.

    Aliases are shared node objects in the composed graph, so each node's
    expanded size is computed once (memoised) and the count costs one pass
    over the text's nodes however large the expansion would be.

    Raises:
        ValueError: the expansion exceeds ``limit`` or an alias refers to itself.
    """
    sizes: dict[int, int] = {}
    active: set[int] = set()

    def size(node: yaml.Node) -> int:
        key = id(node)
        if key in sizes:
            return sizes[key]
        if key in active:
            raise ValueError("an alias refers to the node that contains it")
        active.add(key)
        total = 1
        if isinstance(node, yaml.SequenceNode):
            children = node.value
        elif isinstance(node, yaml.MappingNode):
            children = [n for pair in node.value for n in pair]
        else:
            children = []
        for child in children:
            total += size(child)
            if total > limit:
                raise ValueError(f"aliases expand to more than {limit} nodes (an alias bomb?)")
        active.discard(key)
        sizes[key] = total
        return total

    return size(root)


def load_yaml(path: Path | str, max_bytes: int = MAX_YAML_BYTES) -> Any:
    """Load a YAML file safely and bounded; every failure is a ``DatasetError`` naming the file.

    Args:
        path: the file.
        max_bytes: the largest file accepted (``MAX_YAML_BYTES`` by default).
    """
    path = Path(path)
    text = read_text_limited(path, max_bytes)
    if text.startswith("%YAML:1.0"):
        text = text.split("\n", 1)[1] if "\n" in text else ""
    loader: _OpenCVLoader | None = None
    try:
        loader = _OpenCVLoader(text)  # checks the characters: may raise ReaderError
        node = loader.get_single_node()
        if node is None:
            return None
        _expanded_nodes(node, MAX_YAML_NODES)
        return loader.construct_document(node)
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        where = f"line {mark.line + 1}" if mark is not None else None
        problem = getattr(exc, "problem", None) or str(exc)
        raise DatasetError(path, f"invalid YAML: {problem}", where) from exc
    except RecursionError as exc:
        raise DatasetError(path, "invalid YAML: nested too deeply") from exc
    except ValueError as exc:
        # Also scalars that look like dates but are not ("2001-02-30").
        raise DatasetError(path, f"invalid YAML value: {exc}") from exc
    finally:
        if loader is not None:
            loader.dispose()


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

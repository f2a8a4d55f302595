"""Path confinement: the one home of "this path must stay inside that folder".

Two sides use it.  Readers: a dataset is untrusted input, so every file a
reader opens is resolved (symbolic links included) and must lie inside the
dataset's root or a declared extra root (a topics file's own folder); a
``data.csv`` symlinked to ``/etc/passwd`` is refused, not read.  The runner:
``OUT/<name>/.manifests/*.json`` is data that anybody could have edited (an
OUT folder received from a colleague), so every path it names is checked to
be a plain relative path that stays inside ``OUT/<name>/`` before anything
is hashed, replaced or deleted there.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path, PurePosixPath

from hybridnav.datasets.errors import DatasetError, StageError
from hybridnav.datasets.limits import printable


def resolved(path: Path) -> Path | None:
    """``path`` with every symbolic link followed, or ``None`` when that is impossible
    (a symlink loop, a component that cannot be read)."""
    try:
        return path.resolve()
    except (OSError, RuntimeError, ValueError):
        # Python 3.11 raises RuntimeError for a symlink loop, ValueError for a NUL byte.
        return None


def is_inside(path: Path, root: Path) -> bool:
    """Whether ``path``, resolved, is ``root`` (resolved) or lies below it."""
    target, base = resolved(path), resolved(root)
    return target is not None and base is not None and target.is_relative_to(base)


def overlap(a: Path, b: Path) -> bool:
    """Whether one of two folders is (or is inside) the other, after resolving both."""
    return is_inside(a, b) or is_inside(b, a)


def confine_read(path: Path, roots: Sequence[Path], what: str = "file") -> Path:
    """``path`` resolved, after checking that it stays inside one of ``roots``.

    Raises:
        DatasetError: the path resolves outside every root, or cannot be
            resolved (a symlink loop); the message never shows the target's
            contents, only the path as given.
    """
    target = resolved(path)
    if target is None:
        raise DatasetError(path, f"{what} cannot be resolved (a symbolic link loop?)")
    if not any(target.is_relative_to(r) for r in (resolved(Path(r)) for r in roots) if r):
        raise DatasetError(path, f"{what} points outside the dataset (a symbolic link or '..')")
    return target


def relative_output(rel: str) -> str:
    """Check a path a manifest lists (or a stage wrote) as a plain relative POSIX path.

    Raises:
        StageError: an absolute path, a ``..`` or empty component, a backslash or
            a control character: nothing a stage writes looks like that.
    """
    parts = PurePosixPath(rel).parts
    if (
        not rel
        or rel.startswith("/")
        or "\\" in rel
        or not rel.isprintable()
        or any(p in ("", ".", "..") for p in parts)
    ):
        raise StageError(f"output path '{printable(rel, 120)}' is not a path inside OUT/<name>/")
    return rel


def confine_output(out_dir: Path, rel: str) -> Path:
    """``out_dir / rel`` after checking it stays inside ``out_dir`` (its folders included).

    The last component is not followed: replacing or unlinking a symbolic link
    acts on the link itself, never on what it points to, and the folders above
    it must resolve inside ``out_dir`` so that no link in between leads out.

    Raises:
        StageError: ``rel`` is not a plain relative path, or a folder on the way
            is a link out of ``out_dir``.
    """
    path = out_dir / relative_output(rel)
    if not is_inside(path.parent, out_dir):
        raise StageError(f"output path '{printable(rel, 120)}' leads outside {out_dir}")
    return path

"""The documented maxima of hybridnav's input parsing, and how text from inputs is shown.

Every number here is a guarantee written down in ``docs/safety.md``: a file
or value beyond it is refused with one line, before it can cost gigabytes or
minutes.  They are generous for real recordings (the largest real
``sensor.yaml`` is a few kB, the largest real camera 2 MP) and small enough
that the worst accepted input is parsed in well under a second.

``printable`` is the one place where text coming from an input (a dataset
name, a YAML value, a file name) is made safe for a terminal and bounded in
length: error messages and names shown to the user go through it.
"""

from __future__ import annotations

MAX_YAML_BYTES = 1 << 20
"""Largest ``dataset.yaml``, ``sensor.yaml``, config, topics, extrinsics or calibration
YAML (and TOML config) read: 1 MiB.  Real ones are a few kB (decision 23-bounded-parsing)."""
MAX_YAML_NODES = 100_000
"""Most YAML nodes a document may have once its aliases are expanded; an alias
"billion laughs" expands to 10^9 and is refused before it is constructed."""
MAX_IMAGE_PIXELS = 64_000_000
"""Most pixels an image header may declare (8000 x 8000); decoding a 60000² PNG would
need 3.6 GB, and no camera of this sensor class comes near 64 MP."""
MAX_MESSAGE_CHARS = 400
"""Longest problem text of a one-line error; the rest is cut and counted."""
MAX_VALUE_CHARS = 80
"""Longest input value quoted inside an error message."""
MAX_NAME_CHARS = 100
"""Longest dataset name: it becomes a folder name (255 bytes at most on Linux file
systems, with room for the runner's own suffixes) and a table cell."""


def printable(text: str, limit: int = MAX_MESSAGE_CHARS) -> str:
    """``text`` with control and other non-printable characters escaped, cut to ``limit``.

    Terminal escape sequences in a dataset name or a YAML value must never
    reach the terminal raw, and an expanded value must never make a "one-line"
    error megabytes long.
    """
    out = []
    length = 0
    for i, ch in enumerate(text):
        shown = ch if ch.isprintable() else ch.encode("unicode_escape").decode("ascii")
        if length + len(shown) > limit:
            return "".join(out) + f"… ({len(text) - i} more characters)"
        out.append(shown)
        length += len(shown)
    return "".join(out)


def name_problem(name: str) -> str | None:
    """Why ``name`` cannot be a dataset name (a folder under OUT, a terminal line), or ``None``."""
    if name in ("", ".", ".."):
        return "is empty or a relative folder name"
    if len(name) > MAX_NAME_CHARS:
        return f"is {len(name)} characters long (at most {MAX_NAME_CHARS})"
    if not name.isprintable():
        return "holds control or other non-printable characters"
    if "/" in name or "\\" in name or name.startswith("."):
        return "holds a path separator or starts with '.'"
    return None

"""Image files and image messages: cheap integrity checks and decoding with OpenCV.

A recording of thousands of images may hold one that was cut short when
the disk filled up; users expect that frame to be skipped and counted, not
the session refused.  The stream therefore runs a cheap check on every
file (present, non-empty, the PNG or JPEG start and end markers in place)
without decoding it, and decoding happens only when a stage asks for the
pixels.  A file that passes the check but still fails to decode raises
``DatasetError`` naming it.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.limits import MAX_IMAGE_PIXELS

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_END = b"IEND\xaeB`\x82"
"""The IEND chunk type and its CRC: the last 8 bytes of every complete PNG."""
JPEG_START = b"\xff\xd8"
JPEG_END = b"\xff\xd9"
HEADER_BYTES = 1 << 18
"""Bytes read to find an image's declared size: PNG's IHDR is at byte 16, a JPEG's
SOF marker follows its APP segments (EXIF, ICC), at most 64 kB each in practice."""
_JPEG_SOF = {0xC0, 0xC1, 0xC2, 0xC3, 0xC5, 0xC6, 0xC7, 0xC9, 0xCA, 0xCB, 0xCD, 0xCE, 0xCF}
_JPEG_NO_LENGTH = {0x01, *range(0xD0, 0xD8)}


def declared_size(head: bytes) -> tuple[int, int] | None:
    """``(width, height)`` an image's header declares, from its first bytes.

    ``None`` for a format other than PNG and JPEG or a header that does not say
    within ``head`` (OpenCV's own limit then applies).  Reading the header is
    how a 60000 x 60000 PNG is refused before OpenCV allocates 3.6 GB for it.
    """
    if head.startswith(PNG_SIGNATURE) and len(head) >= 24 and head[12:16] == b"IHDR":
        return int.from_bytes(head[16:20], "big"), int.from_bytes(head[20:24], "big")
    if not head.startswith(JPEG_START):
        return None
    i = 2
    while i + 4 <= len(head):
        if head[i] != 0xFF:
            return None
        marker = head[i + 1]
        if marker == 0xFF:
            i += 1
            continue
        if marker in _JPEG_NO_LENGTH:
            i += 2
            continue
        length = int.from_bytes(head[i + 2 : i + 4], "big")
        if marker in _JPEG_SOF and i + 9 <= len(head):
            height = int.from_bytes(head[i + 5 : i + 7], "big")
            return int.from_bytes(head[i + 7 : i + 9], "big"), height
        if length < 2:
            return None
        i += 2 + length
    return None


def size_problem(head: bytes) -> str | None:
    """Why an image whose file starts with ``head`` must not be decoded, or ``None``."""
    size = declared_size(head)
    if size is None:
        return None
    width, height = size
    if width * height > MAX_IMAGE_PIXELS:
        return (
            f"image header declares {width}x{height} pixels, "
            f"above the limit of {MAX_IMAGE_PIXELS} pixels"
        )
    return None


def image_file_problem(path: Path) -> str | None:
    """Why ``path`` cannot be a complete image, or ``None`` when it looks intact.

    Only the first and last bytes are read, so checking every frame of a long
    session costs two small reads per file.
    """
    try:
        size = path.stat().st_size
    except FileNotFoundError:
        return "image file not found"
    except OSError as exc:
        return f"image file not readable ({exc.strerror})"
    if size == 0:
        return "empty image file"
    suffix = path.suffix.lower()
    if suffix not in (".png", ".jpg", ".jpeg"):
        return None
    try:
        with open(path, "rb") as fh:
            head = fh.read(HEADER_BYTES)
            fh.seek(max(0, size - 16))
            tail = fh.read()
    except OSError as exc:
        return f"image file not readable ({exc.strerror})"
    if suffix == ".png":
        if not head.startswith(PNG_SIGNATURE):
            return "corrupt PNG (no PNG signature)"
        if not tail.endswith(PNG_END):
            return "corrupt PNG (truncated: no IEND chunk at the end)"
        return size_problem(head)
    if not head.startswith(JPEG_START):
        return "corrupt JPEG (no start-of-image marker)"
    if JPEG_END not in tail:
        return "corrupt JPEG (truncated: no end-of-image marker)"
    return size_problem(head)


def normalise(image: np.ndarray) -> np.ndarray:
    """Grey (H, W) or BGR (H, W, 3), uint8 or uint16: the forms ``CameraFrame.image`` promises."""
    if image.ndim == 3 and image.shape[2] == 4:
        return cv2.cvtColor(image, cv2.COLOR_BGRA2BGR)
    if image.ndim == 3 and image.shape[2] == 1:
        return image[:, :, 0]
    return image


def read_image_file(path: Path, record: str) -> np.ndarray:
    """Decode an image file with OpenCV, unchanged bit depth.

    Raises:
        DatasetError: the file is missing or OpenCV cannot decode it.
    """
    if not path.is_file():
        raise DatasetError(path, "image file not found", record)
    try:
        with open(path, "rb") as fh:
            problem = size_problem(fh.read(HEADER_BYTES))
    except OSError as exc:
        raise DatasetError(path, f"image file not readable ({exc.strerror})", record) from exc
    if problem is not None:
        raise DatasetError(path, problem, record)
    try:
        image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    except cv2.error as exc:
        raise DatasetError(path, "unreadable or corrupt image (OpenCV refused it)", record) from exc
    if image is None:
        raise DatasetError(path, "unreadable or corrupt image", record)
    return normalise(image)


def decode_image_bytes(data: bytes | np.ndarray, path: Path, record: str) -> np.ndarray:
    """Decode a compressed image (PNG, JPEG, ...) held in memory, as a bag's CompressedImage."""
    buf = np.frombuffer(data, dtype=np.uint8)
    problem = size_problem(buf[:HEADER_BYTES].tobytes())
    if problem is not None:
        raise DatasetError(path, problem, record)
    try:
        image = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    except cv2.error as exc:
        raise DatasetError(path, "unreadable or corrupt compressed image", record) from exc
    if image is None:
        raise DatasetError(path, "unreadable or corrupt compressed image", record)
    return normalise(image)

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

PNG_SIGNATURE = b"\x89PNG\r\n\x1a\n"
PNG_END = b"IEND\xaeB`\x82"
"""The IEND chunk type and its CRC: the last 8 bytes of every complete PNG."""
JPEG_START = b"\xff\xd8"
JPEG_END = b"\xff\xd9"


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
    with open(path, "rb") as fh:
        head = fh.read(8)
        fh.seek(max(0, size - 16))
        tail = fh.read()
    if suffix == ".png":
        if head != PNG_SIGNATURE:
            return "corrupt PNG (no PNG signature)"
        if not tail.endswith(PNG_END):
            return "corrupt PNG (truncated: no IEND chunk at the end)"
        return None
    if not head.startswith(JPEG_START):
        return "corrupt JPEG (no start-of-image marker)"
    if JPEG_END not in tail:
        return "corrupt JPEG (truncated: no end-of-image marker)"
    return None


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
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise DatasetError(path, "unreadable or corrupt image", record)
    return normalise(image)


def decode_image_bytes(data: bytes | np.ndarray, path: Path, record: str) -> np.ndarray:
    """Decode a compressed image (PNG, JPEG, ...) held in memory, as a bag's CompressedImage."""
    buf = np.frombuffer(data, dtype=np.uint8)
    image = cv2.imdecode(buf, cv2.IMREAD_UNCHANGED) if buf.size else None
    if image is None:
        raise DatasetError(path, "unreadable or corrupt compressed image", record)
    return normalise(image)

"""The X-junction test of chessboard corners on drawn boards: clean, and with ring markers.

A marker printed in a corner square (the real hokuyo-chessboard board has them)
leaves the inner corner beside it a grid corner to OpenCV but not an
X-junction; its sub-pixel position is biased, so it must be dropped, and on a
clean board none may be.
"""

from __future__ import annotations

import cv2
import numpy as np
from hybridnav.stages.calibrate.checkerboard_corners import find_corners_px, junction_scores
from hybridnav.stages.calibrate.config import CornerSettings

COLS, ROWS, SQ = 9, 6, 40


def board_image(markers: bool) -> np.ndarray:
    """A 10 × 7-square board, the top-left square black; rings in the four corner squares."""
    img = np.full((7 * SQ + 120, 10 * SQ + 120), 230, np.uint8)
    for r in range(7):
        for c in range(10):
            if (r + c) % 2 == 0:
                x, y = 60 + c * SQ, 60 + r * SQ
                img[y : y + SQ, x : x + SQ] = 25
    if markers:
        for r, c in ((0, 0), (0, 9), (6, 0), (6, 9)):
            centre = (60 + c * SQ + SQ // 2, 60 + r * SQ + SQ // 2)
            fill = 230 if (r + c) % 2 == 0 else 25
            cv2.circle(img, centre, int(0.32 * SQ), fill, 3, lineType=cv2.LINE_AA)
    return cv2.GaussianBlur(img, (5, 5), 1.0)


def _scores(markers: bool):
    img = board_image(markers)
    px = find_corners_px(img, (COLS, ROWS))
    assert px is not None
    return junction_scores(img, px, (COLS, ROWS), CornerSettings().ring_radius)


def test_clean_board_keeps_every_corner() -> None:
    s = _scores(markers=False)
    assert s.is_x(CornerSettings()).all()
    assert np.min(s.half_turn) > 0.95 and np.max(s.quarter_turn) < -0.8


def test_corners_beside_ring_markers_are_not_x_junctions() -> None:
    keep = _scores(markers=True).is_x(CornerSettings())
    dropped = set(np.flatnonzero(~keep).tolist())
    beside = {0, COLS - 1, COLS * (ROWS - 1), COLS * ROWS - 1}  # the grid's four corners
    assert dropped == beside, dropped

"""Calibration stand definitions (SPEC section 3): their parameters and their geometry in O.

These are *definitions* — the shapes the contract describes — shared by the
simulator (which renders them) and the estimators (which look for them).
Nothing here measures anything: every computation that an estimator is
checked on lives in the estimator, and the simulator finds its truth by its
own ray casting.

Frame O (SPEC section 2): origin at the centre of the stand's square, x
normal to the plates pointing from the front plate to the back plate, y to
the right and z down as seen by a sensor facing the stand.  Points on a plate
are given in (y, z) on that plate.
"""

from __future__ import annotations

import math
from typing import Annotated, Literal

import numpy as np
from pydantic import BaseModel, ConfigDict, Field, model_validator

Length = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]

CORNERS = ("A", "B", "C", "D")
"""Square corners and their rings: top-left, bottom-left, bottom-right, top-right."""

_CORNER_SIGNS = {"A": (-1.0, -1.0), "B": (-1.0, 1.0), "C": (1.0, 1.0), "D": (1.0, -1.0)}


class _Stand(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid")


class RingStand(_Stand):
    """Parameters shared by the two ring-marker stands."""

    b: Length = 0.60
    """Side of the square (m)."""
    c: Length = 0.08
    """Offset of each ring tab's centre beyond the square's corner, along y and z (m)."""
    r_out: Length = 0.045
    """Outer radius of the black annulus (m)."""
    r_in: Length = 0.030
    """Inner radius of the black annulus (m)."""
    r_tab: Length = 0.06
    """Radius of the white tab disc carrying the annulus (m)."""

    @model_validator(mode="after")
    def _check_rings(self) -> RingStand:
        if not self.r_in < self.r_out < self.r_tab:
            raise ValueError("ring radii must satisfy r_in < r_out < r_tab")
        if self.r_tab >= self.c * math.sqrt(2.0):
            raise ValueError("ring tabs (r_tab) would overlap the square: need r_tab < c·√2")
        return self

    def corner_yz(self, name: str) -> np.ndarray:
        """(y, z) of a square corner A, B, C or D."""
        sy, sz = _CORNER_SIGNS[name]
        return np.array([sy * self.b / 2.0, sz * self.b / 2.0])

    def ring_centres_O(self) -> np.ndarray:
        """Ring marker centres in O, shape (4, 3), in the order of ``CORNERS`` (all at x = 0)."""
        off = self.b / 2.0 + self.c
        return np.array(
            [[0.0, sy * off, sz * off] for sy, sz in (_CORNER_SIGNS[n] for n in CORNERS)]
        )

    def front_plate_yz(self) -> np.ndarray:
        """Front (grey) plate at x = 0: the right triangle A-B-D, vertices (3, 2)."""
        return np.array([self.corner_yz("A"), self.corner_yz("B"), self.corner_yz("D")])


class Morozov2024Stand(RingStand):
    """The paper's modified stand: front triangle A-B-D, back triangle behind the diagonal."""

    type: Literal["morozov2024"] = "morozov2024"
    d: Length = 0.15
    """Distance of the back plate behind the front plate, along +x (m)."""
    m: Length = 0.05
    """Perpendicular overlap of the back plate's hypotenuse beyond the diagonal B–D (m)."""

    def back_plate_yz(self) -> np.ndarray:
        """Back (orange) plate at x = d, vertices (3, 2): right angle at C, legs along the
        square's bottom and right edges, hypotenuse parallel to B–D moved ``m`` up-left.

        The hypotenuse is the line y + z = −√2·m, so each leg is b + √2·m long and
        reaches √2·m past B and past D (the literal reading of SPEC 3.1).
        """
        h = self.b / 2.0
        s = math.sqrt(2.0) * self.m
        return np.array([[h, h], [-h - s, h], [h, -h - s]])


class Hoang2014Stand(RingStand):
    """The original stand of Hoang et al. (2014): the front triangle A-B-D alone."""

    type: Literal["hoang2014"] = "hoang2014"


class CheckerboardStand(_Stand):
    """A planar chessboard at x = 0 of O, its corner grid centred on the origin."""

    type: Literal["checkerboard"] = "checkerboard"
    inner_corners: tuple[Annotated[int, Field(ge=2)], Annotated[int, Field(ge=2)]] = (9, 6)
    """Inner corners along y (cols) and along z (rows), as OpenCV's pattern size."""
    square: Length = 0.089
    """Side of one square (m)."""
    board_size: tuple[Length, Length] = (0.9, 0.6)
    """Physical board width (along y) and height (along z) (m)."""

    @model_validator(mode="after")
    def _check_board(self) -> CheckerboardStand:
        cols, rows = self.inner_corners
        if (
            self.board_size[0] <= (cols - 1) * self.square
            or self.board_size[1] <= (rows - 1) * self.square
        ):
            raise ValueError("board_size must be larger than the span of the inner corners")
        return self

    def corners_O(self) -> np.ndarray:
        """Inner corners in O, shape (cols·rows, 3), row by row from the top-left, as OpenCV
        lists them for an upright board."""
        cols, rows = self.inner_corners
        y = (np.arange(cols) - (cols - 1) / 2.0) * self.square
        z = (np.arange(rows) - (rows - 1) / 2.0) * self.square
        zz, yy = np.meshgrid(z, y, indexing="ij")
        return np.column_stack([np.zeros(zz.size), yy.ravel(), zz.ravel()])

    def outline_yz(self) -> np.ndarray:
        """Board outline (4, 2) in (y, z): top-left, bottom-left, bottom-right, top-right."""
        w, h = self.board_size[0] / 2.0, self.board_size[1] / 2.0
        return np.array([[-w, -h], [-w, h], [w, h], [w, -h]])


Stand = Annotated[
    Morozov2024Stand | Hoang2014Stand | CheckerboardStand, Field(discriminator="type")
]
"""Any stand, told apart by its ``type`` key in ``dataset.yaml``."""

STAND_TYPES = ("morozov2024", "hoang2014", "checkerboard")


def plate_polygons_O(stand: Stand) -> list[np.ndarray]:
    """The stand's flat targets as polygons (k, 3) in O: the board, or the front plate and
    (morozov2024) the back plate — the 'calibration area' of paper Fig. 7, also drawn in
    the recording."""
    if isinstance(stand, CheckerboardStand):
        return [np.column_stack([np.zeros(4), stand.outline_yz()])]
    out = [np.column_stack([np.zeros(3), stand.front_plate_yz()])]
    if isinstance(stand, Morozov2024Stand):
        out.append(np.column_stack([np.full(3, stand.d), stand.back_plate_yz()]))
    return out

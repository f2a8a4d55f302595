"""Veiling ("shadow") points of a 2D scan: returns strung along a beam across a depth edge.

A beam whose footprint straddles the edge of a near surface returns a range between the
near and the far surface (a mixed return), which lies on neither.  It is a small share of
the beams but, being off every surface, each one fills a voxel of its own in the map
(demo session, horizontal laser along the true trajectory: 0.66 % of the beams, 9 % of
its voxels, and a mean distance to the scene of 60 mm against 5 mm for the vertical
laser).  The test is the one of ROS ``laser_filters``' ``ScanShadowsFilter``: the segment
from a point to a neighbouring beam's point makes an angle with the beam; a surface seen
at a real incidence gives an angle well away from 0° and 180°, a veil gives nearly 0° or
180°.  Points at a grazing incidence below the threshold go too: their ranges are the
least accurate the scanner gives.
"""

from __future__ import annotations

import numpy as np


def veiling_mask(
    ranges: np.ndarray, angle_increment: float, min_angle_rad: float, neighbors: int
) -> np.ndarray:
    """Mask of the beams whose segment to any of the ``neighbors`` beams on either side
    is within ``min_angle_rad`` of the beam's own line (NaN ranges are never veiling and
    never make a neighbour veiling).

    Args:
        ranges: (N,) ranges in beam order, NaN for no return.
        angle_increment: angle between consecutive beams, radians.
        min_angle_rad: the segment-to-beam angle below which (or above π minus which) a
            point is a veil.
        neighbors: how many beams on each side are compared.
    """
    r = np.asarray(ranges, dtype=float)
    veil = np.zeros(r.shape[0], dtype=bool)
    tan_min = np.tan(min_angle_rad)
    for k in range(1, neighbors + 1):
        if k >= r.shape[0]:
            break
        d = k * abs(angle_increment)
        near, far = r[:-k], r[k:]
        with np.errstate(invalid="ignore"):
            for a, b, side in ((near, far, slice(None, -k)), (far, near, slice(k, None))):
                along = b * np.cos(d) - a
                across = b * np.sin(d)
                hit = across < tan_min * np.abs(along)
                veil[side] |= hit & np.isfinite(a) & np.isfinite(b)
    return veil

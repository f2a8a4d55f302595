"""The veiling filter: mixed returns at a depth edge go, surfaces seen at an angle stay."""

from __future__ import annotations

import numpy as np
from hybridnav.stages.map.shadows import veiling_mask

INC = np.radians(0.25)
ANGLES = np.arange(-540, 541) * INC
MIN_ANGLE = np.radians(10.0)


def _wall_ranges(distance: float, normal_angle: float) -> np.ndarray:
    """Ranges to an infinite wall ``distance`` away whose normal points along
    ``normal_angle`` (NaN where a beam does not meet it within 30 m)."""
    cos = np.cos(ANGLES - normal_angle)
    with np.errstate(divide="ignore"):
        r = np.where(cos > 1e-6, distance / cos, np.nan)
    return np.where(r < 30.0, r, np.nan)


def test_mixed_returns_at_a_depth_edge_are_veiling():
    """A box face 5 m ahead of a wall 10 m ahead, one mixed return at each edge."""
    r = _wall_ranges(10.0, 0.0)
    box = slice(500, 581)
    r[box] = _wall_ranges(5.0, 0.0)[box]
    r[499], r[581] = 7.0, 8.5
    veil = veiling_mask(r, INC, MIN_ANGLE, 1)
    assert veil[499] and veil[581]
    edges = {498, 499, 500, 580, 581, 582}
    flagged = set(np.flatnonzero(veil)) - edges
    assert all(abs(ANGLES[i]) > np.radians(80) for i in flagged), sorted(flagged)


def test_surfaces_seen_at_an_angle_stay_and_grazing_ones_go():
    """On a wall 4 m away, beams meeting it more than 10° off its plane stay; beyond
    80° from its normal (grazing below 10°) they are veiling."""
    r = _wall_ranges(4.0, 0.0)
    veil = veiling_mask(r, INC, MIN_ANGLE, 1)
    incidence = np.degrees(np.abs(ANGLES))
    ok = np.isfinite(r)
    assert not veil[ok & (incidence < 79.0)].any()
    assert veil[ok & (incidence > 81.0)].all()


def test_missing_returns_never_veil_their_neighbours():
    r = _wall_ranges(4.0, 0.0)
    r[[300, 302, 304]] = np.nan
    veil = veiling_mask(r, INC, MIN_ANGLE, 2)
    assert not veil[(np.abs(ANGLES) < np.radians(60.0))].any()
    assert not veil[np.isnan(r)].any()

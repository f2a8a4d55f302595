"""Position of a plate's edge in a scan, from the mixed returns that straddle it.

A beam whose footprint falls partly on the near plate and partly on what
lies behind reports a range between the two (``r = f·r_near + (1 − f)·r_far``,
f the fraction of the beam's *energy* from the near plate).  Two readings:

* ``beam_centre``: the edge lies inside the footprint of the mixed
  beam(s): their centre, uncertain uniformly over their width (σ = width/√12).
  Unbiased whatever the two surfaces reflect.
* ``mixed_fraction``: read f from each beam around the jump; with footprints
  of uniform energy ``Σ_k f_k = e + 1/2``, ``e`` the edge's position in beam
  increments from the last beam wholly on the plate — sub-beam, but f is the
  energy fraction, not the area fraction, so two surfaces of different
  reflectance bias it (measured on the simulator: 0.1–0.17 beam increments,
  with a consistent sign per edge).
* ``interval``: lasers that report pure returns (thin beams, first / last /
  strongest echo) give no beam between the surfaces; the edge lies somewhere
  between the last beam on the plate and the first wholly beyond it: the
  middle, σ = that width/√12.  Where inside the footprint an echo laser switches
  surfaces (a first echo reads the plate wider) is one unknown of the session,
  estimated by the joint refinement (``Edge.outward``).
* ``auto`` (default): chosen per session from the scans (``edge_response.py``);
  ``mixed_fraction`` until then.

When nothing returns from behind (the far side is out of range), only the
last beam on the plate is known: the edge lies uniformly between it and the
first beam without a return.
"""

from __future__ import annotations

import math

import numpy as np
from hybridnav.stages.calibrate.config import LaserSettings
from hybridnav.stages.calibrate.observations import Edge
from hybridnav.stages.calibrate.segmentation import AveragedScan, Line

WINDOW = 4
"""Beams beyond the last plate beam searched for mixed returns."""
CONSISTENT_SIGMA = 3.0
"""A beam within this many sigma of a surface's range lies on that surface."""


def line_point(line: Line, bearing: float) -> np.ndarray:
    """Where the ray at ``bearing`` meets ``line`` (x, y in L)."""
    u = np.array([math.cos(bearing), math.sin(bearing)])
    return u * (line.offset / float(u @ line.normal))


def far_ranges(scan: AveragedScan, beams: np.ndarray, far: Line | None) -> np.ndarray | None:
    """Range of the surface behind the edge at each beam of the window.

    A fitted line when the far side is a segment; else the farthest return in
    the window (the background behind the plate, possibly seen through a gap a
    beam wide), taken as constant; ``None`` when nothing returned from behind.
    """
    if far is not None:
        return far.range_at(scan.angles[beams])
    r = scan.ranges[beams[1:]]
    finite = r[np.isfinite(r)]
    if len(finite) == 0:
        return None
    return np.full(len(beams), float(finite.max()))


def edge_at(
    scan: AveragedScan,
    near: Line,
    end: int,
    direction: int,
    far: Line | None,
    settings: LaserSettings,
) -> Edge:
    """The edge beyond beam ``end`` (the near plate's last beam) in the index ``direction``.

    Args:
        scan: the view's averaged scan.
        near: line of the plate that ends here.
        end: index of the plate's last beam before the edge.
        direction: +1 when the edge lies towards higher beam indices, else -1.
        far: line of the surface seen behind the edge, when it is a segment.
        settings: model error of the beam profile.
    """
    n = len(scan.ranges)
    steps = np.arange(WINDOW + 1)
    beams = end + direction * steps
    inside = (beams >= 0) & (beams < n)
    beams, steps = beams[inside], steps[inside]
    r = scan.ranges[beams]
    sig = scan.sigma[beams]
    r_near = near.range_at(scan.angles[beams])
    r_far = far_ranges(scan, beams, far)
    e, var = 0.5, settings.beam_footprint**2 / 12.0
    mixed = False
    transition: int | None = None
    if r_far is not None and len(beams) > 1:
        gap = r_far - r_near
        clear = np.abs(gap) > 10.0 * sig
        between = (
            np.isfinite(r)
            & (np.abs(r - r_near) > CONSISTENT_SIGMA * sig)
            & (np.abs(r - r_far) > CONSISTENT_SIGMA * sig)
            & ((r - r_near) * (r_far - r) > 0.0)
        )
        if bool(np.all(clear[:2])):
            transition = int(np.sum(between & clear))
        with np.errstate(invalid="ignore", divide="ignore"):
            f = np.where(np.abs(gap) > 1e-6, (r_far - r) / gap, np.nan)
        on_far = ~np.isfinite(r) | (np.abs(r - r_far) < CONSISTENT_SIGMA * sig)
        on_far[0] = False
        m = int(np.argmax(on_far)) if np.any(on_far) else len(beams) - 1
        f_used = np.zeros(m + 1)
        f_used[0] = 1.0 if abs(r[0] - r_near[0]) < 2.0 * sig[0] else np.clip(f[0], 0.0, 1.0)
        var_f = 0.0
        for k in range(1, m + 1):
            if not np.isfinite(r[k]) or (
                k == m and on_far[k] and abs(r[k] - r_far[k]) < 2.0 * sig[k]
            ):
                continue
            f_used[k] = np.clip(f[k], 0.0, 1.0)
            var_f += (sig[k] / max(abs(gap[k]), 1e-6)) ** 2
        if f_used[0] < 1.0:
            var_f += (sig[0] / max(abs(gap[0]), 1e-6)) ** 2
        if settings.edge_model == "interval" and m > 1:
            # Beams between the last pure plate beam and the first pure far one (averaged
            # jittered scans, an echo chosen at random): the edge lies anywhere between.
            e, var = 0.5 * m, (m * settings.beam_footprint) ** 2 / 12.0
        elif var_f > 0.0 and np.isfinite(f_used).all() and settings.edge_model != "interval":
            mixed = True
            if settings.edge_model in ("mixed_fraction", "auto"):
                e = float(np.clip(f_used.sum() - 0.5, -0.5, m + 0.5))
                var = var_f + settings.edge_model_sigma**2
            else:
                # The edge lies in the footprints of the mixed beams (steps 1 … m-1), or
                # in that of the last plate beam if only it is mixed: their centre,
                # uniformly uncertain over their width.
                mixed_steps = [k for k in range(m + 1) if 0.0 < f_used[k] < 1.0] or [0]
                lo, hi = min(mixed_steps), max(mixed_steps)
                e = 0.5 * (lo + hi)
                var = ((hi - lo + 1) * settings.beam_footprint) ** 2 / 12.0
    bearing = scan.angle_at(end + direction * e)
    sigma = math.sqrt(var) * abs(scan.angle_increment)
    return Edge(
        bearing=bearing,
        sigma=sigma,
        point_L=line_point(near, bearing),
        mixed=mixed,
        outward=float(direction * scan.angle_increment),
        transition_beams=transition,
    )

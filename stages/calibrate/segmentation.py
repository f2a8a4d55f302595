"""Line segments of a 2D scan: adaptive breakpoints, then split-and-merge with weighted fits.

The stand does not move during a view, so the view's scans are first
averaged beam by beam (range noise falls with √n; a beam counts when at
least half of the scans returned).  Breakpoints follow Borges and Aldon
(2004): consecutive returns belong to one surface unless they lie farther
apart than a surface seen at the grazing angle λ would put them
(``r·sin Δφ / sin(λ − Δφ)``) plus a few sigma.  Each cluster is split where
a point lies too far from its weighted line fit (split-and-merge, as in the
adaptive line extraction the paper cites) and neighbours that fit one line
are merged again.  Line fits weight each point by its noise along the line's
normal (range noise times the cosine of the incidence), so that a far or
grazing beam does not pull a plate's line.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hybridnav.datasets.records import LaserScan
from hybridnav.stages.calibrate.config import LaserSettings

MAX_GAP_BEAMS = 2
"""NaN beams a surface may skip (drop-outs) without being broken."""
MAX_OCCLUDED_BEAMS = 15
"""Widest occluder (in beams, ~4° here) across which two pieces of one plate are joined: a
post or a hand, never the stand itself in front of the room."""
MAX_OCCLUDERS = 3
"""Segments (occluders) that may lie between two pieces of one plate."""


@dataclass(frozen=True)
class AveragedScan:
    """The view's scans averaged per beam."""

    angles: np.ndarray
    """(N,) beam angles (rad)."""
    ranges: np.ndarray
    """(N,) mean range (m), NaN where fewer than half of the scans returned."""
    sigma: np.ndarray
    """(N,) 1-sigma of the mean range (m)."""
    n_scans: int
    angle_increment: float

    @property
    def points(self) -> np.ndarray:
        """(N, 2) beam end points in the scan plane (NaN rows where no return)."""
        return np.column_stack(
            [self.ranges * np.cos(self.angles), self.ranges * np.sin(self.angles)]
        )

    def angle_at(self, index: float) -> float:
        """Bearing of a (fractional) beam index."""
        return float(self.angles[0] + index * self.angle_increment)


@dataclass(frozen=True)
class Line:
    """``normal · p = offset`` in the scan plane, ``offset > 0`` (normal points away from L)."""

    normal: np.ndarray
    offset: float

    def range_at(self, angles: np.ndarray) -> np.ndarray:
        """Range along each beam to the line (inf where a beam runs parallel or away)."""
        d = np.cos(angles) * self.normal[0] + np.sin(angles) * self.normal[1]
        with np.errstate(divide="ignore"):
            r = np.where(d > 1e-9, self.offset / d, np.inf)
        return r

    @property
    def direction(self) -> np.ndarray:
        return np.array([-self.normal[1], self.normal[0]])


@dataclass(frozen=True)
class Segment:
    """Consecutive beams on one straight surface."""

    first: int
    last: int
    """Beam indices of the two ends (first < last)."""
    indices: np.ndarray
    """Beams of the segment (valid ones, ascending)."""
    line: Line
    rms_sigma: float
    """RMS of the whitened residuals (≈ 1 for a clean plane)."""

    @property
    def n(self) -> int:
        return len(self.indices)


def average_scans(scans: list[LaserScan], range_sigma: float) -> AveragedScan:
    """Average the view's scans beam by beam (they share their beam angles)."""
    R = np.array([s.ranges for s in scans], dtype=float)
    valid = np.isfinite(R)
    count = valid.sum(axis=0)
    with np.errstate(invalid="ignore", divide="ignore"):
        mean = np.where(valid, R, 0.0).sum(axis=0) / count
    keep = count * 2 >= len(scans)
    mean = np.where(keep & (count > 0), mean, np.nan)
    sigma = range_sigma / np.sqrt(np.maximum(count, 1))
    first = scans[0]
    return AveragedScan(first.angles, mean, sigma, len(scans), float(first.angle_increment))


def fit_line(
    points: np.ndarray, angles: np.ndarray, sigma_r: np.ndarray
) -> tuple[Line, np.ndarray]:
    """Weighted total-least-squares line; returns it and the whitened normal residuals.

    Weights are ``1 / (σ_r · cos(incidence))²``, recomputed once with the line's
    own normal (two passes of iteratively reweighted least squares).
    """
    w = 1.0 / sigma_r**2
    line = _weighted_tls(points, w)
    for _ in range(2):
        u = np.column_stack([np.cos(angles), np.sin(angles)])
        cos_inc = np.clip(np.abs(u @ line.normal), 0.05, 1.0)
        w = 1.0 / (sigma_r * cos_inc) ** 2
        line = _weighted_tls(points, w)
    res = (points @ line.normal - line.offset) * np.sqrt(w)
    return line, res


def _weighted_tls(points: np.ndarray, w: np.ndarray) -> Line:
    """Weighted orthogonal line fit (closed form of the 2×2 scatter's eigenvectors)."""
    c = (w[:, None] * points).sum(axis=0) / w.sum()
    d = points - c
    sxx = float(w @ (d[:, 0] ** 2))
    syy = float(w @ (d[:, 1] ** 2))
    sxy = float(w @ (d[:, 0] * d[:, 1]))
    phi = 0.5 * np.arctan2(2.0 * sxy, sxx - syy)  # direction of largest spread
    n = np.array([-np.sin(phi), np.cos(phi)])
    off = float(n @ c)
    if off < 0:
        n, off = -n, -off
    return Line(n, off)


def breakpoint_clusters(scan: AveragedScan, settings: LaserSettings) -> list[np.ndarray]:
    """Runs of valid beams that no adaptive breakpoint separates."""
    valid = np.flatnonzero(np.isfinite(scan.ranges))
    if len(valid) == 0:
        return []
    lam = math.radians(settings.breakpoint_lambda_deg)
    pts = scan.points[valid]
    gap = np.diff(valid)
    dphi = abs(scan.angle_increment) * gap
    r_prev = scan.ranges[valid[:-1]]
    sig = np.maximum(scan.sigma[valid[:-1]], scan.sigma[valid[1:]])
    grazing = r_prev * np.sin(dphi) / np.sin(np.maximum(lam - dphi, 1e-3))
    limit = grazing + settings.breakpoint_sigma * sig
    jump = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    breaks = np.flatnonzero((gap - 1 > MAX_GAP_BEAMS) | (jump > limit)) + 1
    return np.split(valid, breaks)


def segment_scan(scan: AveragedScan, settings: LaserSettings) -> list[Segment]:
    """Straight segments of a scan, in beam order (segments shorter than 3 beams dropped)."""
    out: list[Segment] = []
    for cluster in breakpoint_clusters(scan, settings):
        pieces = _split(scan, cluster, settings)
        out.extend(_merge(scan, pieces, settings))
    return out


def _make(scan: AveragedScan, idx: np.ndarray) -> tuple[Segment, np.ndarray]:
    pts = scan.points[idx]
    line, res = fit_line(pts, scan.angles[idx], scan.sigma[idx])
    rms = float(np.sqrt(np.mean(res**2)))
    return Segment(int(idx[0]), int(idx[-1]), idx, line, rms), res


def _quick_residuals(scan: AveragedScan, idx: np.ndarray) -> np.ndarray:
    """Whitened normal residuals of one weighted TLS pass (enough to decide a split)."""
    pts = scan.points[idx]
    line = _weighted_tls(pts, 1.0 / scan.sigma[idx] ** 2)
    th = scan.angles[idx]
    cos_inc = np.clip(np.abs(np.cos(th) * line.normal[0] + np.sin(th) * line.normal[1]), 0.05, 1.0)
    return (pts @ line.normal - line.offset) / (scan.sigma[idx] * cos_inc)


def _too_far(
    scan: AveragedScan, idx: np.ndarray, res: np.ndarray, settings: LaserSettings
) -> np.ndarray:
    """Residuals beyond both the sigma threshold and the metric floor."""
    metric = np.abs(res) * scan.sigma[idx]
    return (np.abs(res) > settings.split_sigma) & (metric > settings.split_min_m)


def _split(scan: AveragedScan, idx: np.ndarray, settings: LaserSettings) -> list[np.ndarray]:
    if len(idx) < 3:
        return [idx]
    res = _quick_residuals(scan, idx)
    bad = _too_far(scan, idx, res, settings)
    if not np.any(bad):
        return [idx]
    k = int(np.argmax(np.where(bad, np.abs(res), -1.0)))
    if k == 0:
        return [idx[:1], *_split(scan, idx[1:], settings)]
    if k == len(idx) - 1:
        return [*_split(scan, idx[:-1], settings), idx[-1:]]
    left, right = idx[:k], idx[k + 1 :]
    # The farthest point is a corner or a mixed return: give it to the side it fits, if any.
    pieces = [*_split(scan, left, settings), idx[k : k + 1], *_split(scan, right, settings)]
    return pieces


def _merge(scan: AveragedScan, pieces: list[np.ndarray], settings: LaserSettings) -> list[Segment]:
    """Join neighbouring pieces whose union still fits one line; drop runs under 3 beams."""
    merged: list[np.ndarray] = []
    for piece in pieces:
        if merged and len(merged[-1]) >= 2 and len(piece) >= 1:
            union = np.concatenate([merged[-1], piece])
            res = _quick_residuals(scan, union)
            if not np.any(_too_far(scan, union, res, settings)):
                merged[-1] = union
                continue
        merged.append(piece)
    return [_make(scan, m)[0] for m in merged if len(m) >= 3]


def join_occluded(
    scan: AveragedScan, segments: list[Segment], settings: LaserSettings
) -> list[Segment]:
    """Join the pieces of one surface that something nearer (a post, a hand) cuts apart.

    Two segments in beam order are one plate seen past an occluder when they lie
    on one line (within the split tolerance) and every return between them is
    nearer than that line.  The joined segment keeps the outer ends of its pieces,
    so that its edges are still the plate's.
    """
    out: list[Segment] = []
    for seg in segments:
        for j in range(len(out) - 1, max(len(out) - 2 - MAX_OCCLUDERS, -1), -1):
            if _same_surface(scan, out[j], seg, settings):
                idx = np.concatenate([out[j].indices, seg.indices])
                del out[j + 1 :]  # the occluders in between are not plates
                out[j] = _make(scan, idx)[0]
                break
        else:
            out.append(seg)
    return out


def _same_surface(scan: AveragedScan, a: Segment, b: Segment, settings: LaserSettings) -> bool:
    between = np.arange(a.last + 1, b.first)
    if len(between) == 0 or len(between) > MAX_OCCLUDED_BEAMS or min(a.n, b.n) < 3:
        return False
    if float(a.line.normal @ b.line.normal) < math.cos(
        math.radians(2.0 * settings.parallel_tol_deg / 3.0)
    ):
        return False
    union = np.concatenate([a.indices, b.indices])
    if np.any(_too_far(scan, union, _quick_residuals(scan, union), settings)):
        return False
    r = scan.ranges[between]
    finite = np.isfinite(r)
    if not np.any(finite):
        return False
    line = _weighted_tls(scan.points[union], 1.0 / scan.sigma[union] ** 2)
    r_line = line.range_at(scan.angles[between])
    nearer = r[finite] < r_line[finite] - settings.split_sigma * scan.sigma[between][finite]
    return bool(np.all(nearer))

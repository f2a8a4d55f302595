"""The observations of every view flattened into arrays, for the joint least squares.

Three kinds of measurement, each with the noise it really has:

* target points (ring centres or chessboard corners): undistorted pixels,
  σ estimated from how well the per-view plate poses fit them;
* laser returns on a plate: the *range* along the beam, σ = range noise over
  √(scans averaged); predicted by cutting the beam's ray with the plate's plane;
* plate edges: the *bearing* at which the scan crosses an edge of the stand
  (p2, p3, p4, the back plate's own edge when seen through the gap, the
  board's sides), σ from the edge model (mixed return or half a beam).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from hybridnav.datasets.geometry import invert_T, transform_points
from hybridnav.datasets.stands import CheckerboardStand, Morozov2024Stand
from hybridnav.stages.calibrate.observations import View

SQRT2 = math.sqrt(2.0)
MIN_TARGET_SIGMA_PX = 0.01


def edge_lines_O(stand) -> dict[str, tuple[np.ndarray, np.ndarray]]:
    """Every edge a scan may cross, as (its midpoint, unit direction) in O."""
    return {name: (mid, d) for name, (mid, d, _) in edge_segments_O(stand).items()}


def edge_segments_O(stand) -> dict[str, tuple[np.ndarray, np.ndarray, float]]:
    """Every edge a scan may cross, as (midpoint, unit direction, half length) in O."""
    z = np.array([0.0, 0.0, 1.0])
    if isinstance(stand, CheckerboardStand):
        w, hh = stand.board_size[0] / 2.0, stand.board_size[1] / 2.0
        return {
            "left": (np.array([0.0, -w, 0.0]), z, hh),
            "right": (np.array([0.0, w, 0.0]), z, hh),
        }
    h = stand.b / 2.0
    diag = np.array([0.0, 1.0, -1.0]) / SQRT2
    edges = {"p2": (np.array([0.0, -h, 0.0]), z, h), "p3": (np.zeros(3), diag, SQRT2 * h)}
    if isinstance(stand, Morozov2024Stand):
        s = SQRT2 * stand.m  # the back plate's legs reach s past B and D (SPEC 3.1)
        edges["p4"] = (np.array([stand.d, h, -s / 2.0]), z, h + s / 2.0)
        edges["p3b"] = (np.array([stand.d, -s / 2.0, -s / 2.0]), diag, SQRT2 * (h + s / 2.0))
    return edges


def plate_x(stand, label: str) -> float:
    """x of a plate's plane in O."""
    return stand.d if label == "back" else 0.0


@dataclass(frozen=True)
class JointData:
    """Flattened measurements of the views (index ``view`` into ``t_ns``)."""

    t_ns: tuple[int, ...]
    T0_C_O: np.ndarray
    """(N, 4, 4) starting plate poses."""
    tgt_view: np.ndarray
    tgt_O: np.ndarray
    tgt_px: np.ndarray
    tgt_sigma: float
    pl_view: np.ndarray
    pl_dir: np.ndarray
    """(P, 3) beam directions in L."""
    pl_r: np.ndarray
    pl_sigma: np.ndarray
    pl_x0: np.ndarray
    ed_view: np.ndarray
    ed_P0: np.ndarray
    ed_D: np.ndarray
    ed_theta: np.ndarray
    ed_sigma: np.ndarray
    ed_outward: np.ndarray
    """(E,) bearing change per angle increment away from each edge's plate (rad)."""
    ed_name: tuple[str, ...] = ()
    """Name of each edge (p2, p3, …), for the outlier messages."""

    @property
    def n_views(self) -> int:
        return len(self.t_ns)


def target_sigma(views: list[View]) -> float:
    """Pooled σ of the target points from the per-view pose fits (2N − 6 dof each)."""
    num, dof = 0.0, 0
    for v in views:
        assert v.target is not None
        n = len(v.target.points_O)
        num += v.target.reproj_rms_px**2 * n
        dof += 2 * n - 6
    return max(math.sqrt(num / max(dof, 1)), MIN_TARGET_SIGMA_PX)


def _side_swap(view: View, stand, T_C_L: np.ndarray, names: tuple[str, str]) -> bool:
    """True when the initial estimate says the segment's two ends are labelled the wrong
    way round (a single plate ends in a jump on both sides)."""
    assert view.laser is not None and view.target is not None
    T_L_O = invert_T(T_C_L) @ view.target.T_C_O
    lines = edge_lines_O(stand)
    pred = [_cut_bearing(T_L_O, *lines[n]) for n in names]
    meas = [view.laser.edges[n].bearing for n in names]
    straight = sum(abs(_wrap(p - m)) for p, m in zip(pred, meas, strict=True))
    crossed = abs(_wrap(pred[0] - meas[1])) + abs(_wrap(pred[1] - meas[0]))
    return crossed < straight


def _cut_bearing(T_L_O: np.ndarray, P0: np.ndarray, D: np.ndarray) -> float:
    p = transform_points(T_L_O, P0)
    d = T_L_O[:3, :3] @ D
    if abs(d[2]) < 1e-12:
        return math.nan
    x = p - p[2] / d[2] * d
    return math.atan2(x[1], x[0])


def _wrap(a: float) -> float:
    return (a + math.pi) % (2.0 * math.pi) - math.pi if math.isfinite(a) else math.pi


def build(
    views: list[View],
    stand,
    T_C_L: np.ndarray,
    use_edges: bool,
    board_edges: bool,
    sigma_px: float | None,
) -> JointData:
    """Arrays of every measurement of the (valid) ``views``."""
    single = {"hoang2014": ("p2", "p3"), "checkerboard": ("left", "right")}.get(stand.type)
    lines = edge_lines_O(stand)
    tv, tO, tpx = [], [], []
    pv, pdir, pr, ps, px0 = [], [], [], [], []
    ev, eP, eD, eth, es, en, eo = [], [], [], [], [], [], []
    for i, v in enumerate(views):
        assert v.target is not None and v.laser is not None
        n = len(v.target.points_O)
        tv.append(np.full(n, i))
        tO.append(v.target.points_O)
        tpx.append(v.target.points_px)
        for label, seg in v.laser.segments.items():
            pv.append(np.full(len(seg.angles), i))
            pdir.append(
                np.column_stack([np.cos(seg.angles), np.sin(seg.angles), np.zeros(len(seg.angles))])
            )
            pr.append(seg.ranges)
            ps.append(seg.sigma)
            px0.append(np.full(len(seg.angles), plate_x(stand, label)))
        if not use_edges or (stand.type == "checkerboard" and not board_edges):
            continue
        edges = dict(v.laser.edges)
        if single is not None and _side_swap(v, stand, T_C_L, single):
            edges = {single[0]: edges[single[1]], single[1]: edges[single[0]]}
        for name, edge in edges.items():
            P0, D = lines[name]
            ev.append(i)
            eP.append(P0)
            eD.append(D)
            eth.append(edge.bearing)
            es.append(edge.sigma)
            en.append(name)
            eo.append(edge.outward)
    sigma = target_sigma(views) if sigma_px is None else sigma_px

    def cat(parts, shape):
        return np.concatenate(parts) if parts else np.zeros(shape)

    return JointData(
        t_ns=tuple(v.t_ns for v in views),
        T0_C_O=np.array([v.target.T_C_O for v in views]),  # type: ignore[union-attr]
        tgt_view=cat(tv, (0,)).astype(int),
        tgt_O=cat(tO, (0, 3)),
        tgt_px=cat(tpx, (0, 2)),
        tgt_sigma=sigma,
        pl_view=cat(pv, (0,)).astype(int),
        pl_dir=cat(pdir, (0, 3)),
        pl_r=cat(pr, (0,)),
        pl_sigma=cat(ps, (0,)),
        pl_x0=cat(px0, (0,)),
        ed_view=np.asarray(ev, dtype=int),
        ed_P0=np.asarray(eP, dtype=float).reshape(-1, 3),
        ed_D=np.asarray(eD, dtype=float).reshape(-1, 3),
        ed_theta=np.asarray(eth, dtype=float),
        ed_sigma=np.asarray(es, dtype=float),
        ed_outward=np.asarray(eo, dtype=float),
        ed_name=tuple(en),
    )

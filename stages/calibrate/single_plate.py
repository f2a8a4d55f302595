"""Single-plate targets: the original stand (hoang2014) and the chessboard.

Both show in a scan as one segment ending in jumps to the background on both
sides; which end is which the laser cannot say (the plate's two ends look the
same), so they are named by bearing and the methods settle the side.
"""

from __future__ import annotations

import math
from dataclasses import replace

import numpy as np
from hybridnav.datasets.geometry import invert_T, transform_points
from hybridnav.datasets.stands import CheckerboardStand, Hoang2014Stand
from hybridnav.stages.calibrate.config import LaserSettings
from hybridnav.stages.calibrate.jointdata import edge_segments_O
from hybridnav.stages.calibrate.observations import LaserObservation, PlateSegment, Rejected
from hybridnav.stages.calibrate.placement import Placement, board_half_size
from hybridnav.stages.calibrate.plate_segments import (
    background_return,
    edge_towards,
    ends_in_jump,
    plate_segment,
)
from hybridnav.stages.calibrate.segmentation import AveragedScan, Segment


def _singleplate_segment(
    scan: AveragedScan,
    segments: list[Segment],
    min_len: float,
    max_len: float,
    placement: Placement,
    settings: LaserSettings,
    label: str,
    names: tuple[str, str],
    check_edges: dict | None = None,
) -> LaserObservation:
    """One plate segment ending in jumps on both sides; ``names[0]`` is the higher-bearing end.

    ``check_edges``: edge lines in O the two ends must lie on (either way round) when
    the placement has a guess of ``T_CL``.
    """
    found = plate_candidates(
        scan, segments, min_len, max_len, placement, settings, label, names, check_edges
    )
    if not found:
        raise Rejected(f"laser: no {label} plate segment on the laser line")
    return min(found, key=lambda c: c[0])[1]


def plate_candidates(
    scan: AveragedScan,
    segments: list[Segment],
    min_len: float,
    max_len: float,
    placement: Placement,
    settings: LaserSettings,
    label: str,
    names: tuple[str, str],
    check_edges: dict | None = None,
) -> list[tuple[float, LaserObservation]]:
    """Every segment that could be the plate, with its placement misfit (smaller: likelier).

    The single best one is the choice of one view alone; the checkerboard's segment
    choice across views (``board_consensus``) looks at all of them.
    """
    found: list[tuple[float, LaserObservation]] = []
    sign = 1 if scan.angle_increment > 0 else -1
    for k, seg in enumerate(segments):
        if seg.n < settings.min_points:
            continue
        if not (ends_in_jump(seg, scan, seg.first, -1) and ends_in_jump(seg, scan, seg.last, 1)):
            continue
        e_lo = edge_towards(scan, segments, k, seg.first, -1, settings)
        e_hi = edge_towards(scan, segments, k, seg.last, 1, settings)
        length = float(np.linalg.norm(e_hi.point_L - e_lo.point_L))
        if not min_len < length < max_len:
            continue
        score = placement.score(scan.points[seg.indices], label, settings)
        if score is None:
            continue
        high, low = (e_hi, e_lo) if sign > 0 else (e_lo, e_hi)
        if check_edges and not placement.edges_ok(
            {names[0]: high, names[1]: low}, check_edges, True, settings
        ):
            continue
        end_high, end_low = (seg.last, seg.first) if sign > 0 else (seg.first, seg.last)
        obs = LaserObservation(
            segments={
                label: plate_segment(label, scan, seg, [e_lo, e_hi], settings.beam_footprint)
            },
            edges={names[0]: high, names[1]: low},
            n_scans=scan.n_scans,
            p1=background_return(scan, end_high, sign),
            p5=background_return(scan, end_low, -sign),
        )
        found.append((score, obs))
    return found


def find_hoang(
    scan: AveragedScan,
    segments: list[Segment],
    stand: Hoang2014Stand,
    placement: Placement,
    settings: LaserSettings,
) -> LaserObservation:
    """p2 and p3 of the original stand: one plate segment with a jump at each end.

    Which end is p2 (the left edge) the laser alone cannot say; it is provisionally
    the end at the higher bearing (left for a laser whose z axis points up the stand)
    and the method settles the side for the whole session.
    """
    return _singleplate_segment(
        scan, segments, 0.1 * stand.b, 1.6 * stand.b, placement, settings, "front", ("p2", "p3"),
        edge_segments_O(stand),
    )  # fmt: skip


def trim_to_board(
    obs: LaserObservation, stand: CheckerboardStand, placement: Placement
) -> LaserObservation:
    """Keep the board beams that an estimate of ``T_CL`` puts on the board.

    With a noisy scanner a hand or an arm just behind the board's edge continues
    its segment; once ``T_CL`` is roughly known, those beams fall outside the
    board's outline and are dropped from the plate constraint.
    """
    assert placement.T_C_L is not None
    seg = obs.segments["board"]
    p_O = transform_points(invert_T(placement.T_C_O) @ placement.T_C_L, seg.points_L)
    half = board_half_size(stand)
    keep = np.all(np.abs(p_O[:, 1:]) <= half, axis=1)
    trimmed = PlateSegment(
        seg.label, seg.angles[keep], seg.ranges[keep], seg.sigma[keep], seg.normal, seg.offset
    )
    return replace(obs, segments={"board": trimmed})


def board_candidates(
    scan: AveragedScan,
    segments: list[Segment],
    stand: CheckerboardStand,
    placement: Placement,
    settings: LaserSettings,
) -> list[tuple[float, LaserObservation]]:
    """Every segment of the scan that could be the chessboard (length, jumps, placement)."""
    w, h = stand.board_size
    return plate_candidates(
        scan,
        segments,
        0.3 * min(w, h),
        1.2 * math.hypot(w, h),
        placement,
        settings,
        "board",
        ("left", "right"),
    )


def find_board(
    scan: AveragedScan,
    segments: list[Segment],
    stand: CheckerboardStand,
    placement: Placement,
    settings: LaserSettings,
) -> LaserObservation:
    """The chessboard's segment; its ends are ``left`` (higher bearing) and ``right``.

    With an estimate of ``T_CL`` the segment is trimmed to the board's outline.
    """
    found = board_candidates(scan, segments, stand, placement, settings)
    if not found:
        raise Rejected("laser: no board plate segment on the laser line")
    obs = min(found, key=lambda c: c[0])[1]
    if placement.T_C_L is None:
        return obs
    obs = trim_to_board(obs, stand, placement)
    if len(obs.segments["board"].angles) < settings.min_points:
        raise Rejected("laser: the board segment lies outside the board's outline")
    return obs

"""Scan segmentation and the stand's feature points among clutter, with mixed returns."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hybridnav.datasets.geometry import invert_T, transform_points
from hybridnav.datasets.stands import CheckerboardStand, Hoang2014Stand, Morozov2024Stand
from hybridnav.stages.calibrate.config import LaserSettings
from hybridnav.stages.calibrate.features import find_board, find_hoang, find_morozov
from hybridnav.stages.calibrate.observations import Rejected
from hybridnav.stages.calibrate.placement import Placement, placement_for
from hybridnav.stages.calibrate.segmentation import average_scans, segment_scan

from .synth import LASER, T_C_L_TRUE, WALLS, cast_scan, laser_scans, stand_polygons, stand_pose

SETTINGS = LaserSettings()
INC = LASER.angle_increment
SQ2 = math.sqrt(2.0)


def _truth(stand, T_C_O: np.ndarray) -> dict[str, np.ndarray]:
    """True cuts of the laser plane with the stand's edges, in L (x, y)."""
    T_L_O = invert_T(T_C_L_TRUE) @ T_C_O
    h = stand.b / 2.0
    lines = {"p2": ([0.0, -h, 0.0], [0, 0, 1.0]), "p3": ([0.0, 0.0, 0.0], [0, 1 / SQ2, -1 / SQ2])}
    if isinstance(stand, Morozov2024Stand):
        lines["p4"] = ([stand.d, h, 0.0], [0, 0, 1.0])
    out = {}
    for name, (P0, D) in lines.items():
        p = transform_points(T_L_O, np.array(P0))
        d = T_L_O[:3, :3] @ np.array(D)
        out[name] = (p - p[2] / d[2] * d)[:2]
    return out


def _view(stand, T_C_O, rng, n_scans=10, walls=WALLS, sigma=0.01, dropout=0.0):
    T_O_L = invert_T(T_C_O) @ T_C_L_TRUE
    ranges = []
    for _ in range(n_scans):
        r = cast_scan(stand_polygons(stand), T_O_L, walls, rng, sigma)
        r[rng.random(len(r)) < dropout] = np.nan
        ranges.append(r)
    scan = average_scans(laser_scans(ranges), sigma)
    return scan, segment_scan(scan, SETTINGS)


POSES = [
    (2.0, 0.1, 0.12, (8, 10, 5)),
    (1.4, -0.2, 0.14, (-12, -25, 10)),
    (2.6, 0.3, 0.1, (15, 20, -10)),
]


@pytest.mark.parametrize("pose", POSES, ids=["ahead", "oblique-gap", "far"])
def test_morozov_features_sub_beam(pose) -> None:
    """p2…p4 found among walls, a box and a post; their bearings within a quarter beam."""
    stand = Morozov2024Stand()
    rng = np.random.default_rng(7)
    T_C_O = stand_pose(*pose)
    scan, segments = _view(stand, T_C_O, rng)
    obs = find_morozov(scan, segments, stand, Placement(T_C_O, None, 0.5), SETTINGS)
    truth = _truth(stand, T_C_O)
    for name, p in truth.items():
        e = obs.edges[name]
        assert e.mixed, name
        assert abs(e.bearing - math.atan2(p[1], p[0])) < 0.25 * INC, name
        assert np.linalg.norm(e.point_L - p) < 0.004, name
    assert len(obs.segments["front"].angles) > 10 and len(obs.segments["back"].angles) > 10


def test_oblique_view_sees_the_gap_between_the_plates() -> None:
    """Turned 25°, the background shows between the diagonal and the back plate: the back
    plate's own edge is then an extra feature (p3b) and p3 still sits on the diagonal."""
    stand = Morozov2024Stand()
    T_C_O = stand_pose(*POSES[1])
    scan, segments = _view(stand, T_C_O, np.random.default_rng(8))
    obs = find_morozov(scan, segments, stand, Placement(T_C_O, None, 0.5), SETTINGS)
    assert "p3b" in obs.edges
    p3 = _truth(stand, T_C_O)["p3"]
    assert np.linalg.norm(obs.feature("p3") - p3) < 0.004


def test_edge_without_background_return() -> None:
    """Nothing behind the plate returns (open space): the edge lies halfway between the
    last beam on the plate and the first without a return."""
    stand = Morozov2024Stand()
    T_C_O = stand_pose(*POSES[0])
    scan, segments = _view(stand, T_C_O, np.random.default_rng(9), walls=[])
    obs = find_morozov(scan, segments, stand, Placement(T_C_O, None, 0.5), SETTINGS)
    truth = _truth(stand, T_C_O)
    for name in ("p2", "p4"):
        e = obs.edges[name]
        assert not e.mixed
        assert abs(e.bearing - math.atan2(truth[name][1], truth[name][0])) < 0.75 * INC
    assert obs.edges["p3"].mixed  # the back plate returns behind the diagonal


def test_single_scan_with_dropouts() -> None:
    """One scan (real recordings), 3 % missing returns: still found, within one beam."""
    stand = Morozov2024Stand()
    T_C_O = stand_pose(*POSES[0])
    scan, segments = _view(stand, T_C_O, np.random.default_rng(10), n_scans=1, dropout=0.03)
    obs = find_morozov(scan, segments, stand, Placement(T_C_O, None, 0.5), SETTINGS)
    truth = _truth(stand, T_C_O)
    for name, p in truth.items():
        assert abs(obs.edges[name].bearing - math.atan2(p[1], p[0])) < 1.0 * INC, name


def test_laser_missing_the_stand_is_rejected() -> None:
    stand = Morozov2024Stand()
    T_C_O = stand_pose(2.0, 0.1, 0.6, (0, 10, 5))  # the scan line passes below the square
    scan, segments = _view(stand, T_C_O, np.random.default_rng(11))
    with pytest.raises(Rejected, match="p2…p4 not on the laser line"):
        find_morozov(scan, segments, stand, Placement(T_C_O, None, 0.5), SETTINGS)


def test_hoang_plate_among_clutter() -> None:
    stand = Hoang2014Stand()
    T_C_O = stand_pose(*POSES[0])
    scan, segments = _view(stand, T_C_O, np.random.default_rng(12))
    obs = find_hoang(scan, segments, stand, Placement(T_C_O, None, 0.5), SETTINGS)
    truth = _truth(stand, T_C_O)
    ends = sorted([obs.feature("p2"), obs.feature("p3")], key=lambda p: math.atan2(p[1], p[0]))
    want = sorted([truth["p2"], truth["p3"]], key=lambda p: math.atan2(p[1], p[0]))
    for got, exp in zip(ends, want, strict=True):
        assert np.linalg.norm(got - exp) < 0.004


def test_board_segment_with_nominal_guide() -> None:
    """A box in the room at the board's distance is told apart by the nominal T_BS."""
    stand = CheckerboardStand()
    T_C_O = stand_pose(1.6, 0.0, 0.1, (5, 20, 10))
    w, h = stand.board_size[0] / 2.0, stand.board_size[1] / 2.0
    board = [(0.0, np.array([[-w, -h], [-w, h], [w, h], [w, -h]]))]
    T_O_L = invert_T(T_C_O) @ T_C_L_TRUE
    rng = np.random.default_rng(13)
    decoy = [(np.array([1.5, 1.2]), np.array([1.6, 2.0]))]  # a 0.8 m panel at ~2 m
    ranges = [cast_scan(board, T_O_L, WALLS + decoy, rng) for _ in range(8)]
    scan = average_scans(laser_scans(ranges), 0.01)
    segments = segment_scan(scan, SETTINGS)
    obs = find_board(scan, segments, stand, placement_for(stand, T_C_O, T_C_L_TRUE, None), SETTINGS)
    p_O = transform_points(T_O_L, obs.segments["board"].points_L)
    assert np.max(np.abs(p_O[:, 0])) < 0.03
    assert np.max(np.abs(p_O[:, 1])) < w


def test_post_in_front_of_the_back_plate() -> None:
    """A post between the laser and the back plate cuts its segment in two: the pieces are
    joined (one plate seen past an occluder) and p4 is still the plate's far edge."""
    from hybridnav.stages.calibrate.segmentation import join_occluded

    stand = Morozov2024Stand()
    T_C_O = stand_pose(*POSES[0])
    truth = _truth(stand, T_C_O)
    mid = 0.5 * (truth["p3"] + truth["p4"])
    side = np.array([-mid[1], mid[0]]) / np.linalg.norm(mid) * 0.02
    post = (0.7 * mid - side, 0.7 * mid + side)
    scan, segments = _view(stand, T_C_O, np.random.default_rng(14), walls=[*WALLS, post])
    placement = Placement(T_C_O, None, 0.5)
    with pytest.raises(Rejected):
        find_morozov(scan, segments, stand, placement, SETTINGS)
    joined = join_occluded(scan, segments, SETTINGS)
    assert len(joined) == len(segments) - 2  # two pieces and the post become one plate
    obs = find_morozov(scan, joined, stand, placement, SETTINGS)
    for name, p in truth.items():
        assert np.linalg.norm(obs.feature(name) - p) < 0.004, name


def test_beam_centre_edge_model_is_unbiased() -> None:
    """The mixed beam's centre as the edge: within half a beam, σ of a uniform beam."""
    stand = Morozov2024Stand()
    settings = SETTINGS.model_copy(update={"edge_model": "beam_centre"})
    errors = []
    for k, pose in enumerate(POSES):
        T_C_O = stand_pose(*pose)
        scan, segments = _view(stand, T_C_O, np.random.default_rng(20 + k))
        obs = find_morozov(scan, segments, stand, Placement(T_C_O, None, 0.5), settings)
        for name, p in _truth(stand, T_C_O).items():
            e = obs.edges[name]
            errors.append((e.bearing - math.atan2(p[1], p[0])) / INC)
            widths = e.sigma / INC * math.sqrt(12.0)  # one or two mixed beams' footprints
            assert abs(widths - round(widths)) < 1e-9 and round(widths) in (1, 2)
    assert np.max(np.abs(errors)) < 0.5

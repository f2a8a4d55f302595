"""Scan-to-scan ICP on scenes ray-cast with open3d: accuracy, the gate schedule, refusals."""

from __future__ import annotations

import numpy as np
import open3d as o3d
import pytest
from hybridnav.stages.fuse.config import ScanMatchSettings
from hybridnav.stages.fuse.scanmatch import match_scans, planar_scan

SIGMA = 0.01
MOTION = (2.5, 0.04, 0.01)
"""Laser motion between the two scans: x, y (m), yaw (rad): 0.5 s at 5 m/s."""


def _street(seed: int) -> o3d.t.geometry.RaycastingScene:
    """Façades 6 m either side of a 60 m street, each building set back by its own few
    decimetres (so the street's length is observable), and a few posts on the kerb."""
    rng = np.random.default_rng(seed)
    mesh = o3d.geometry.TriangleMesh()
    for side in (-1.0, 1.0):
        x = -30.0
        while x < 30.0:
            width = rng.uniform(4.0, 9.0)
            setback = rng.uniform(0.0, 0.6)
            box = o3d.geometry.TriangleMesh.create_box(width, 3.0, 10.0)
            y0 = 6.0 + setback if side > 0 else -9.0 - setback
            mesh += box.translate((x, y0, -5.0))
            x += width
        for px in rng.uniform(-25.0, 25.0, 4):
            mesh += o3d.geometry.TriangleMesh.create_box(0.2, 0.2, 10.0).translate(
                (px, side * 4.0 - 0.1, -5.0)
            )
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return scene


def _scan(scene: o3d.t.geometry.RaycastingScene, x: float, y: float, yaw: float, seed: int):
    """A 270° 1081-beam scan (UTM-30LX-like) from the laser pose (x, y, yaw), in its frame."""
    rng = np.random.default_rng(seed)
    angles = np.linspace(-0.75 * np.pi, 0.75 * np.pi, 1081)
    d_L = np.column_stack([np.cos(angles), np.sin(angles), np.zeros_like(angles)])
    c, s = np.cos(yaw), np.sin(yaw)
    d_W = d_L @ np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]).T
    rays = np.hstack([np.tile([x, y, 0.0], (len(angles), 1)), d_W]).astype(np.float32)
    r = scene.cast_rays(o3d.core.Tensor(rays))["t_hit"].numpy().astype(float)
    keep = r < 30.0
    r = r[keep] + rng.normal(scale=SIGMA, size=keep.sum())
    return planar_scan(d_L[keep] * r[:, None])


def _planar_T(x: float, y: float, yaw: float) -> np.ndarray:
    c, s = np.cos(yaw), np.sin(yaw)
    T = np.eye(4)
    T[:2, :2] = [[c, -s], [s, c]]
    T[:2, 3] = x, y
    return T


def _error(T_est: np.ndarray) -> tuple[float, float, float]:
    """Along-street, across-street (m) and yaw (rad) error of a match against ``MOTION``."""
    E = np.linalg.inv(_planar_T(*MOTION)) @ T_est
    return float(E[0, 3]), float(E[1, 3]), float(np.arctan2(E[1, 0], E[0, 0]))


@pytest.fixture(scope="module")
def street_scans():
    scene = _street(seed=3)
    return _scan(scene, 0.0, 0.0, 0.0, seed=1), _scan(scene, *MOTION, seed=2)


@pytest.mark.parametrize("offset", [(0.01, -0.005, 0.001), (-0.02, 0.01, -0.002)])
def test_match_from_a_good_prediction_is_millimetre_accurate(street_scans, offset):
    """A prediction a centimetre off (what the IMU gives over 0.5 s) is corrected to a few
    millimetres in both directions, and the claimed σ covers the remaining error."""
    target, source = street_scans
    init = _planar_T(MOTION[0] + offset[0], MOTION[1] + offset[1], MOTION[2] + offset[2])
    match = match_scans(target, source, init, ScanMatchSettings())
    assert not isinstance(match, str), match
    along, across, yaw = _error(match.T_t_s)
    sigma = np.sqrt(np.diag(np.linalg.inv(match.information))[[3, 4, 2]])
    assert abs(along) < 0.01 and abs(across) < 0.005 and abs(yaw) < 1e-3, (along, across, yaw)
    assert np.all(np.abs([along, across, yaw]) < 3.0 * sigma), (along, across, yaw, sigma)


def _hall() -> o3d.t.geometry.RaycastingScene:
    """A 24 m × 8 m hall: two long walls and two end walls, corners within range."""
    mesh = o3d.geometry.TriangleMesh()
    for origin, size in (
        ((-12.0, 4.0, -5.0), (24.0, 1.0, 10.0)),
        ((-12.0, -5.0, -5.0), (24.0, 1.0, 10.0)),
        ((12.0, -5.0, -5.0), (1.0, 10.0, 10.0)),
        ((-13.0, -5.0, -5.0), (1.0, 10.0, 10.0)),
    ):
        mesh += o3d.geometry.TriangleMesh.create_box(*size).translate(origin)
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(o3d.t.geometry.TriangleMesh.from_legacy(mesh))
    return scene


@pytest.fixture(scope="module")
def hall_scans():
    scene = _hall()
    return _scan(scene, 0.0, 0.0, 0.0, seed=1), _scan(scene, *MOTION, seed=2)


def test_fine_gate_first_avoids_the_corner_bias(hall_scans):
    """With a 0.5 m gate, points near a corner pair with the other wall and pull the match
    along the hall by a centimetre; the default schedule starts at 0.2 m and does not."""
    target, source = hall_scans
    init = _planar_T(MOTION[0] + 0.01, MOTION[1] - 0.005, MOTION[2])
    default = match_scans(target, source, init, ScanMatchSettings())
    wide = match_scans(target, source, init, ScanMatchSettings(max_correspondence_m=(0.5,)))
    assert not isinstance(default, str) and not isinstance(wide, str)
    assert abs(_error(default.T_t_s)[0]) < 0.003, _error(default.T_t_s)
    assert abs(_error(wide.T_t_s)[0]) > 0.008, _error(wide.T_t_s)


def test_wide_gate_is_the_fallback_for_a_poor_prediction(hall_scans):
    """0.3 m off in both directions, no point is within 0.2 m of its wall: the fine gate is
    refused, and the schedule's 0.5 m fallback finds the motion."""
    target, source = hall_scans
    init = _planar_T(MOTION[0] + 0.3, MOTION[1] + 0.3, MOTION[2])
    refused = match_scans(target, source, init, ScanMatchSettings(max_correspondence_m=(0.2,)))
    assert isinstance(refused, str) and refused.startswith("ICP fitness"), refused
    match = match_scans(target, source, init, ScanMatchSettings())
    assert not isinstance(match, str), match
    along, across, yaw = _error(match.T_t_s)
    assert abs(along) < 0.02 and abs(across) < 0.005 and abs(yaw) < 1e-3, (along, across, yaw)


def test_too_few_points_are_refused(street_scans):
    target, source = street_scans
    settings = ScanMatchSettings(min_points=5000)
    assert match_scans(target, source, _planar_T(*MOTION), settings) == "too few laser points"

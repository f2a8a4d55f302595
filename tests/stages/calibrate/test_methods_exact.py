"""Every method on exact synthetic observations recovers T_CL to 1e-6.

Images and scans quantise (pixels, beams), so 1e-6 is reachable only on exact
correspondences: ``exact.py`` builds what perfect detectors would report.  The
paper and Hoang methods are exact only where their flat geometry holds: views
whose scan line is perpendicular to the stand's vertical edges (α = π/2), or a
stand whose plates are (almost) coplanar.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hybridnav.datasets.geometry import make_T, so3_exp
from hybridnav.datasets.stands import CheckerboardStand, Hoang2014Stand, Morozov2024Stand
from hybridnav.stages.calibrate.checkerboard import calibrate_checkerboard
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.hoang import calibrate_hoang
from hybridnav.stages.calibrate.joint import calibrate_joint
from hybridnav.stages.calibrate.paper import calibrate_paper, stand_coordinates
from hybridnav.stages.calibrate.posemath import local

from . import exact
from .synth import T_C_L_TRUE

CONFIG = CalibrateConfig(min_views=3)
NOMINAL = make_T(
    T_C_L_TRUE[:3, :3] @ so3_exp(np.radians([1.5, -2.0, 1.0])),
    T_C_L_TRUE[:3, 3] + [0.01, -0.02, 0.015],
)


def _frame(n: np.ndarray, psi: float, pitch: float, yaw_about_n: float) -> np.ndarray:
    """R_C_O whose y_O lies in the laser plane (normal n) turned by psi within it."""
    u1 = np.array([1.0, 0.0, 0.0]) - n[0] * n
    u1 /= np.linalg.norm(u1)
    u2 = np.cross(n, u1)
    y = math.cos(psi) * u1 + math.sin(psi) * u2
    x = np.cross(y, n)  # in the laser plane, perpendicular to y_O
    x = x if x[2] > 0 else -x
    R = np.column_stack([x, y, np.cross(x, y)])
    return so3_exp(n * yaw_about_n) @ so3_exp(y * pitch) @ R


def _place(R: np.ndarray, dist: float, lateral: float, zc: float) -> np.ndarray:
    """T_C_O with the laser plane cutting the stand at height z_O = zc."""
    t = np.array([lateral, 0.1, dist])
    n, q = T_C_L_TRUE[:3, 2], T_C_L_TRUE[:3, 3]
    z = R[:, 2]
    s = -float(n @ (t - q)) / float(n @ z)
    return make_T(R, t + (s - zc) * z)


def perpendicular_views(stand, count: int = 8, pitch_deg: float = 25.0) -> list:
    """Views whose scan line is perpendicular to the vertical edges (α = π/2); with
    ``pitch_deg = 0`` the scan plane also contains the stand's normal, so the line on
    the back plate is at the same height as on the front plate (flat geometry)."""
    n = T_C_L_TRUE[:3, 2]
    rng = np.random.default_rng(5)
    views = []
    for k in range(count):
        pitch, yaw = (math.radians(rng.uniform(-a, a)) for a in (pitch_deg, 30.0))
        R = _frame(n, 0.0, pitch, yaw)  # turned about y_O and about n: y_O stays in the plane
        T = _place(R, rng.uniform(1.3, 2.6), rng.uniform(-0.4, 0.4), rng.uniform(-0.2, 0.2))
        views.append(exact.stand_view(stand, T, T_C_L_TRUE, 1000 + k))
    return views


def tilted_views(stand, count: int = 10, seed: int = 9) -> list:
    """Views rolled and turned arbitrarily (the scan line crossing p2, p3, p4)."""
    rng = np.random.default_rng(seed)
    from hybridnav.datasets.simulate.stand_poses import rotation

    views = []
    while len(views) < count:
        R = rotation(*(math.radians(rng.uniform(-a, a)) for a in (35.0, 25.0, 20.0)))
        T = _place(R, rng.uniform(1.3, 2.6), rng.uniform(-0.4, 0.4), rng.uniform(-0.15, 0.15))
        v = exact.stand_view(stand, T, T_C_L_TRUE, 2000 + len(views))
        views.append(v)
    return views


def _err(T: np.ndarray) -> float:
    return float(np.max(np.abs(local(T, T_C_L_TRUE))))


@pytest.mark.parametrize("guess", [None, NOMINAL], ids=["no-guess", "nominal"])
def test_paper_exact_perpendicular(guess) -> None:
    stand = Morozov2024Stand()
    views = perpendicular_views(stand, pitch_deg=0.0)
    res = calibrate_paper(views, stand, exact.K, guess, CONFIG)
    assert _err(res.T_C_L) < 1e-6
    assert res.used == len(views)


def test_paper_roots_on_flat_stand_tilted_views() -> None:
    """With plates (almost) coplanar the flat equations hold for any roll: both roots of α
    come out of eq. 5 and the consensus picks the true one in every view."""
    stand = Morozov2024Stand(d=1e-9)
    views = tilted_views(stand)
    res = calibrate_paper(views, stand, exact.K, None, CONFIG)
    assert _err(res.T_C_L) < 1e-6
    roots = {f["alpha_root"] for f in res.features.values()}
    assert roots <= {"1", "2"} and len(roots) == 2  # both roots occur and are told apart


def test_eq_1_to_7_give_the_true_stand_points() -> None:
    stand = Morozov2024Stand(d=1e-9)
    for v in tilted_views(stand, 6, seed=3):
        sc = stand_coordinates(v.laser, stand, euclidean_p34=False)
        T_O_L = np.linalg.inv(v.target.T_C_O) @ T_C_L_TRUE
        truth = [T_O_L @ np.array([*v.laser.feature(k), 0.0, 1.0]) for k in ("p2", "p3", "p4")]
        truth = np.array([p[:3] for p in truth])
        best = min(np.max(np.abs(c - truth)) for c in sc.p_O)
        assert best < 1e-9


def test_hoang_exact_perpendicular() -> None:
    stand = Hoang2014Stand()
    views = perpendicular_views(stand)
    res = calibrate_hoang(views, stand, exact.K, None, CONFIG)
    assert _err(res.T_C_L) < 1e-6


@pytest.mark.parametrize("stand", [Morozov2024Stand(), Hoang2014Stand()], ids=lambda s: s.type)
def test_joint_exact_any_pose(stand) -> None:
    views = tilted_views(stand, 8)
    res = calibrate_joint(views, stand, exact.K, NOMINAL, CONFIG)
    assert _err(res.T_C_L) < 1e-6
    assert np.all(np.isfinite(res.covariance))


def board_views(count: int = 8, one_axis: bool = False) -> tuple[CheckerboardStand, list]:
    stand = CheckerboardStand()
    rng = np.random.default_rng(11)
    from hybridnav.datasets.simulate.stand_poses import rotation

    views = []
    for k in range(count):
        yaw = math.radians(rng.uniform(-35, 35))
        pitch = 0.0 if one_axis else math.radians(rng.uniform(-30, 30))
        roll = 0.0 if one_axis else math.radians(rng.uniform(-15, 15))
        T = _place(
            rotation(yaw, pitch, roll),
            rng.uniform(1.3, 2.5),
            rng.uniform(-0.3, 0.3),
            rng.uniform(-0.1, 0.1),
        )
        views.append(exact.board_view(stand, T, T_C_L_TRUE, 3000 + k))
    return stand, views


def test_checkerboard_exact_without_a_start() -> None:
    """No start and no nominal: the consensus over the views' own segments starts it."""
    _, views = board_views()
    res = calibrate_checkerboard(views, exact.K, None, CONFIG)
    assert _err(res.T_C_L) < 1e-6
    assert not res.warnings


def test_joint_on_board_exact() -> None:
    stand, views = board_views()
    res = calibrate_joint(views, stand, exact.K, NOMINAL, CONFIG)
    assert _err(res.T_C_L) < 1e-6


def test_degenerate_board_motion_is_named() -> None:
    """Boards only turned about their vertical axis leave the laser's height (z_L) free:
    the methods say so instead of returning a confident answer."""
    stand, views = board_views(one_axis=True)
    res = calibrate_checkerboard(views, exact.K, NOMINAL, CONFIG)
    assert any("laser height above the camera" in w for w in res.warnings), res.warnings
    height = res.observability["axes"][5]
    assert height["source"] == "prior" and height["sigma"] > 100.0  # mm: the prior's σ
    assert abs(local(NOMINAL, res.T_C_L)[5]) < 1e-6  # held at the start's height (1 µm)
    joint = calibrate_joint(views, stand, exact.K, NOMINAL, CONFIG)
    assert any("poorly constrained" in w for w in joint.warnings)
    assert np.all(np.isfinite(joint.covariance))

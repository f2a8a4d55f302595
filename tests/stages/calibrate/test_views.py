"""The valid-view rule and every rejection reason, on simulated sessions and exact views."""

from __future__ import annotations

import shutil
from dataclasses import replace

import numpy as np
import pytest
from hybridnav.datasets.errors import CalibrationError
from hybridnav.datasets.geometry import so3_exp
from hybridnav.datasets.native import open_native
from hybridnav.datasets.stands import Morozov2024Stand
from hybridnav.stages.calibrate.calibrate import calibrate_dataset
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.joint import calibrate_joint
from hybridnav.stages.calibrate.paper import Hypothesis, calibrate_paper, root_label

from . import exact
from .synth import T_C_L_TRUE
from .test_methods_exact import NOMINAL, _frame, _place, perpendicular_views, tilted_views

EXPECTED = {
    "ring_out": "rings:",
    "corners_out": "chessboard:",
    "laser_above": "laser:",
    "laser_below": "laser:",
    "laser_partial": "laser:",
}


@pytest.fixture(scope="module")
def morozov_run(morozov_session):
    return calibrate_dataset(morozov_session.open(), CalibrateConfig(min_views=3))


@pytest.mark.parametrize("which", ["morozov_session", "board_session"])
def test_invalid_views_are_rejected_with_their_reason(which, request, morozov_run) -> None:
    session = request.getfixturevalue(which)
    run, _ = (
        morozov_run
        if which == "morozov_session"
        else calibrate_dataset(session.open(), CalibrateConfig(min_views=3))
    )
    kinds = {v.t_ns: v.kind for v in session.clean.views}
    assert set(kinds.values()) - {"valid"}, "the session should hold invalid views"
    for v in run.views:
        kind = kinds[v.t_ns]
        if kind == "valid":
            assert v.valid, (kind, v.reason)
        else:
            assert v.reason is not None and v.reason.startswith(EXPECTED[kind]), (kind, v.reason)
            assert not run.results[run.chosen].outcomes[v.t_ns].accepted


def test_every_invalid_kind_occurs(morozov_session) -> None:
    kinds = {v.kind for v in morozov_session.clean.views}
    assert {"ring_out", "laser_above", "laser_below", "laser_partial"} <= kinds


def test_too_few_valid_views_names_the_reasons(morozov_session) -> None:
    with pytest.raises(CalibrationError) as info:
        calibrate_dataset(morozov_session.open(), CalibrateConfig(min_views=20, method="paper"))
    msg = str(info.value)
    assert "valid view(s) of 10" in msg and "at least 20 needed" in msg
    assert "rings:" in msg and "laser:" in msg


def test_unreadable_image_and_missing_scans(morozov_session, tmp_path) -> None:
    """A frame whose PNG is corrupt inside, and a frame without scans, are rejected."""
    root = tmp_path / "broken"
    shutil.copytree(morozov_session.path, root)
    frames = sorted((root / "cam0" / "data").glob("*.png"))
    data = bytearray(frames[0].read_bytes())
    data[60:4000] = b"\x00" * (4000 - 60)  # signature and IEND intact: only decoding fails
    frames[0].write_bytes(bytes(data))
    t1 = int(frames[1].stem)
    csv = root / "scan0" / "data.csv"
    lines = csv.read_text().splitlines()
    keep = [
        ln for ln in lines if ln.startswith("#") or abs(int(ln.split(",")[0]) - t1) > 400_000_000
    ]
    csv.write_text("\n".join(keep) + "\n")
    run, _ = calibrate_dataset(open_native(root), CalibrateConfig(min_views=3))
    by_t = {v.t_ns: v.reason for v in run.views}
    assert by_t[int(frames[0].stem)].startswith("image:")
    assert by_t[t1] == "laser: no scan near the image time"


def test_outlier_views_are_rejected() -> None:
    """One view whose laser points sit 3 cm off its plates (a mis-assigned segment)."""
    stand = Morozov2024Stand()
    views = tilted_views(stand, 9)
    bad = views[4]
    seg = bad.laser.segments["front"]
    bad_laser = replace(
        bad.laser, segments={**bad.laser.segments, "front": replace(seg, ranges=seg.ranges + 0.03)}
    )
    views[4] = replace(bad, laser=bad_laser)
    res = calibrate_joint(views, stand, exact.K, NOMINAL, CalibrateConfig(min_views=3))
    assert not res.outcomes[bad.t_ns].accepted
    assert res.outcomes[bad.t_ns].reason.startswith("outlier: joint residual")
    assert res.used == 8
    assert np.max(np.abs(res.T_C_L[:3, 3] - T_C_L_TRUE[:3, 3])) < 1e-6


def test_paper_outlier_view() -> None:
    stand = Morozov2024Stand()
    views = perpendicular_views(stand, 9, pitch_deg=0.0)
    bad = views[2]
    e = bad.laser.edges["p2"]
    moved = replace(e, point_L=e.point_L + np.array([0.0, 0.06]))
    views[2] = replace(bad, laser=replace(bad.laser, edges={**bad.laser.edges, "p2": moved}))
    res = calibrate_paper(views, stand, exact.K, None, CalibrateConfig(min_views=3))
    assert res.outcomes[bad.t_ns].reason.startswith("outlier: paper reprojection")


def test_root_label_rule() -> None:
    """The decision rule: the chosen root, roots that coincide in the image, or ambiguous."""
    px = np.zeros((3, 2))
    h1 = Hypothesis(np.zeros((3, 3)), px, np.zeros((3, 3)), np.zeros((3, 3)))
    h2 = replace(h1, px=px + np.array([0.0, 5.0]))
    h_same = replace(h1, px=px + np.array([0.0, 0.5]))
    assert root_label([h1, h2], [0.5, 5.0], 0, 3.0) == "1"
    assert root_label([h1, h2], [5.0, 0.5], 1, 3.0) == "2"
    assert root_label([h1, h2], [2.0, 2.5], 0, 3.0) == "ambiguous"
    assert root_label([h1, h_same], [2.0, 2.5], 0, 3.0) == "1=2"
    assert root_label([h1], [2.0], 0, 3.0) == "1"


def test_ambiguous_view_is_reported_and_not_used() -> None:
    """A noisy view rolled by 8°: its wrong root fits ~40 times worse than the right one,
    so with ``alpha_ambiguity`` raised to 100 it must be reported ambiguous and left out."""
    stand = Morozov2024Stand(d=1e-9)
    views = tilted_views(stand, 8)
    n = T_C_L_TRUE[:3, 2]
    R = _frame(n, 0.0, 0.0, 0.2) @ so3_exp(np.radians([8.0, 0.0, 0.0]))
    near = exact.stand_view(stand, _place(R, 2.0, 0.0, 0.05), T_C_L_TRUE, 99)
    seg = near.laser.segments["front"]
    noisy = replace(
        seg, ranges=seg.ranges + np.random.default_rng(2).normal(0, 0.004, len(seg.ranges))
    )
    views.append(
        replace(near, laser=replace(near.laser, segments={**near.laser.segments, "front": noisy}))
    )
    strict = calibrate_paper(views, stand, exact.K, None, CalibrateConfig(min_views=3))
    assert strict.features[99]["alpha_root"] in ("1", "2") and strict.outcomes[99].accepted
    loose = calibrate_paper(
        views, stand, exact.K, None, CalibrateConfig(min_views=3, alpha_ambiguity=100.0)
    )
    assert loose.features[99]["alpha_root"] == "ambiguous"
    assert "roots of alpha fit alike" in loose.outcomes[99].reason
    assert all(loose.outcomes[v.t_ns].accepted for v in views[:8])

"""The edge model chosen from the data, and edge points recovered whatever the laser does.

One small morozov2024 session (12 views, noise-free images) is seen by several simulated
lasers (``recast_laser``: same poses, another laser model).  The detector must name the
edge response of each, and on noise-free scans the calibration must put the scan line's
cuts of the stand's edges (p2, p3, p4, through its estimate of ``T_CL`` and the measured
plate poses) within 1 mm of the truth — on thin beams (pure returns), on mixed returns,
and on a first-echo laser whose every edge reads half a footprint too far out.
"""

from __future__ import annotations

import numpy as np
import pytest
from hybridnav.datasets.geometry import invert_T
from hybridnav.datasets.records import LaserScan
from hybridnav.datasets.simulate.calibration import (
    CalibrationSimConfig,
    CleanSession,
    NoiseModel,
    feature_rows,
    noisy_views,
    recast_laser,
    render_session,
)
from hybridnav.datasets.simulate.laser_model import LaserModel
from hybridnav.stages.calibrate.calibrate import calibrate_views
from hybridnav.stages.calibrate.config import CalibrateConfig
from hybridnav.stages.calibrate.edge_response import detect_edge_response
from hybridnav.stages.calibrate.jointdata import edge_lines_O
from hybridnav.stages.calibrate.segmentation import average_scans, join_occluded, segment_scan
from hybridnav.stages.calibrate.views import RawView, find_features, observe_target

CLEAN = NoiseModel(pixel_noise=0.0, blur_sigma=0.0, range_sigma=0.0)
NOISY = NoiseModel(pixel_noise=0.0, blur_sigma=0.0, range_sigma=0.01)
CONFIG = CalibrateConfig(overlays=False, bootstrap=0)
SIGMA_FLOOR = 0.001
"""Range σ the estimator weighs noise-free scans with (a zero σ has no weights)."""
MODELS = {
    "mean": (9, LaserModel(), "mixed_fraction"),
    "thin": (1, LaserModel(), "interval"),
    "thin-jitter": (1, LaserModel(angle_jitter=0.5), "mixed_fraction"),
    "first": (9, LaserModel(edge_response="first"), "interval"),
    "last": (9, LaserModel(edge_response="last"), "interval"),
    "strongest": (9, LaserModel(edge_response="strongest"), "interval"),
    "mixed-50%": (9, LaserModel(edge_response="mixed"), "mixed_fraction"),
    "wide": (15, LaserModel(divergence_increments=3.0), "mixed_fraction"),
}


@pytest.fixture(scope="module")
def base():
    cfg = CalibrationSimConfig(
        views=12, scans_per_view=10, seed=424230, invalid_fraction=0.0, noise=CLEAN, supersample=2
    )
    session = render_session(cfg)
    targets = [
        observe_target(nv.image, session.camera, cfg.stand, CONFIG) for nv in noisy_views(session)
    ]
    return session, targets


def _raw(session: CleanSession, targets, noise: NoiseModel) -> list[RawView]:
    sigma = max(noise.range_sigma, SIGMA_FLOOR)
    ls = CONFIG.laser_settings
    out = []
    for i, (view, nv) in enumerate(
        zip(session.views, noisy_views(session, noise=noise, images=False), strict=True)
    ):
        scans = [
            LaserScan(t, r, session.laser.angle_min, session.laser.angle_increment)
            for t, r in zip(session.scan_times_ns(view), nv.scans, strict=True)
        ]
        scan = average_scans(scans, sigma)
        segs = tuple(join_occluded(scan, segment_scan(scan, ls), ls))
        out.append(RawView(view.t_ns, i, len(scans), targets[i], None, scan, segs))
    return out


@pytest.mark.parametrize("name", list(MODELS))
def test_detector_names_the_edge_response(base, name):
    session, targets = base
    subrays, model, expected = MODELS[name]
    s = recast_laser(session, model, subrays)
    views = find_features(_raw(s, targets, NOISY), s.config.stand, s.laser.T_BS, CONFIG)
    response = detect_edge_response(views, CONFIG.laser_settings)
    assert response.edges >= 20
    assert response.model == expected, response.reason
    if name == "wide":
        assert response.footprint >= 2.0


def _cut_L(T_L_O: np.ndarray, P0: np.ndarray, D: np.ndarray) -> np.ndarray:
    p = T_L_O[:3, :3] @ P0 + T_L_O[:3, 3]
    d = T_L_O[:3, :3] @ D
    return (p - p[2] / d[2] * d)[:2]


@pytest.mark.parametrize("name", ["mean", "thin", "first"])
def test_noise_free_edge_points_recovered_within_1mm(base, name):
    session, targets = base
    subrays, model, expected = MODELS[name]
    s = recast_laser(session, model, subrays)
    run = calibrate_views(_raw(s, targets, CLEAN), s.config.stand, s.camera.K, s.laser.T_BS, CONFIG)
    assert run.edge_response is not None and run.edge_response.model == expected
    joint = run.results["joint"]
    assert joint.used >= 10
    truth_L, _, _ = feature_rows(s)
    lines = edge_lines_O(s.config.stand)
    errors = []
    for i, v in enumerate(run.views):
        if not joint.outcomes[v.t_ns].accepted:
            continue
        T_L_O = invert_T(joint.T_C_L) @ v.target.T_C_O
        for k, edge in enumerate(("p2", "p3", "p4")):
            errors.append(np.linalg.norm(_cut_L(T_L_O, *lines[edge]) - truth_L[i, k]))
    rms = float(np.sqrt(np.mean(np.square(errors))))
    assert rms < 0.001, f"edge points {1000 * rms:.2f} mm RMS from the truth"
    if name == "first":  # a first echo reads the plates wider: the offset must say so
        offset, sigma = joint.edge_offset
        assert offset > 0.2 and sigma < 0.1

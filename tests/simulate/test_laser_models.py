"""The simulator's laser models: echoes at edges, jitter, bias, noise growth, recorded options.

The echo logic is checked on hand-made sub-ray distances (what each response must report
is known exactly); a small session per model checks that the choice reaches the scans and
``dataset.yaml``, and that a bad option is one clear error.
"""

from __future__ import annotations

import numpy as np
import pytest
from hybridnav.datasets.errors import ConfigError
from hybridnav.datasets.native import open_native
from hybridnav.datasets.simulate.calibration import render_session
from hybridnav.datasets.simulate.calibration_config import CalibrationSimConfig, NoiseModel
from hybridnav.datasets.simulate.calibration_options import config_from_options
from hybridnav.datasets.simulate.calibration_writer import write_session
from hybridnav.datasets.simulate.echoes import echoes, reported_ranges
from hybridnav.datasets.simulate.laser_model import LaserModel
from hybridnav.datasets.simulate.stand_laser import noisy_ranges
from hybridnav.datasets.stands import Morozov2024Stand

CLEAN = NoiseModel(pixel_noise=0.0, blur_sigma=0.0, range_sigma=0.0)
# One beam, four sub-rays: a near plate (2 m, weak: dark) and a far wall (3 m, bright).
T = np.array([[2.0, 2.0, 3.0, 3.0]])
W = np.full(4, 0.25)
GAIN = np.array([[0.2, 0.2, 0.9, 0.9]])


def test_echoes_split_at_the_pulse_separation():
    r, e = echoes(T, GAIN * W, 0.05)
    np.testing.assert_allclose(r[0, :2], [2.0, 3.0])
    np.testing.assert_allclose(e[0, :2], [0.1, 0.45])
    assert e[0, 2:].sum() == 0.0 and np.isnan(r[0, 2:]).all()


@pytest.mark.parametrize(
    ("response", "expected"),
    [("first", 2.0), ("last", 3.0), ("strongest", 3.0), ("mean", (0.1 * 2 + 0.45 * 3) / 0.55)],
)
def test_each_response_reports_its_echo(response, expected):
    r = reported_ranges(T, W, GAIN, 0.02, response, 0.05)
    np.testing.assert_allclose(r, [expected])


def test_first_echo_ignores_an_echo_below_the_energy_threshold():
    r = reported_ranges(T, W, np.array([[0.01, 0.01, 0.9, 0.9]]), 0.02, "first", 0.05)
    np.testing.assert_allclose(r, [3.0])


def test_mixed_response_draws_mean_or_strongest_with_its_probability():
    t = np.repeat(T, 4000, axis=0)
    g = np.repeat(GAIN, 4000, axis=0)
    r = reported_ranges(t, W, g, 0.02, "mixed", 0.05, 0.3, np.random.default_rng(1))
    mean = (0.1 * 2 + 0.45 * 3) / 0.55
    share = np.mean(np.isclose(r, mean))
    assert np.all(np.isclose(r, mean) | np.isclose(r, 3.0))
    assert abs(share - 0.3) < 0.03


def test_range_noise_grows_with_range():
    from hybridnav.datasets.simulate import rig

    laser = rig.laser_config(range_sigma=0.01)
    clean = np.where(np.arange(laser.num_beams) % 2 == 0, 1.0, 20.0)
    rng = np.random.default_rng(3)
    d = np.array([noisy_ranges(clean, laser, 0.01, rng, 0.002) - clean for _ in range(200)])
    near, far = d[:, ::2].std(), d[:, 1::2].std()
    assert abs(near - 0.012) < 0.001 and abs(far - 0.05) < 0.003


def _session(tmp_path, laser: LaserModel, subrays: int = 9):
    cfg = CalibrationSimConfig(
        views=2, scans_per_view=3, seed=31, invalid_fraction=0.0, noise=CLEAN, supersample=1,
        beam_subrays=subrays, laser=laser,
    )  # fmt: skip
    session = render_session(cfg)
    return session, open_native(write_session(session, tmp_path / "ds"))


def _jump_beams(r: np.ndarray) -> np.ndarray:
    """Beams between a nearer and a farther neighbour, both 3 cm away, at a jump of > 0.4 m
    (a mixed return at an edge of the stand, which stays within 3.9 m)."""
    a, b, c = r[:-2], r[1:-1], r[2:]
    lo, hi = np.minimum(a, c), np.maximum(a, c)
    return np.flatnonzero((b > lo + 0.03) & (b < hi - 0.03) & (hi - lo > 0.4) & (lo < 3.9)) + 1


def test_first_echo_sessions_have_no_mixed_returns_and_record_the_model(tmp_path):
    mean, _ = _session(tmp_path / "m", LaserModel(divergence_increments=2.0))
    first, ds = _session(
        tmp_path / "f", LaserModel(divergence_increments=2.0, edge_response="first")
    )
    n_mean = sum(len(_jump_beams(v.ranges)) for v in mean.views)
    n_first = sum(len(_jump_beams(v.ranges)) for v in first.views)
    assert n_mean >= 6 and n_first == 0
    assert ds.info.notes["laser_model"]["edge_response"] == "first"
    # The near plate looks wider to a first-echo laser: more beams at stand range.
    near_m = sum(int(np.sum(v.ranges < 3.9)) for v in mean.views)
    near_f = sum(int(np.sum(v.ranges < 3.9)) for v in first.views)
    assert near_f > near_m


def test_angle_jitter_casts_every_scan_anew(tmp_path):
    session, ds = _session(tmp_path, LaserModel(angle_jitter=0.5), subrays=1)
    view = session.views[0]
    assert view.scan_ranges is not None and view.scan_ranges.shape == (3, 1081)
    scans = [s.ranges for s in ds.scans("scan0")][:3]
    differ = np.abs(scans[0] - scans[1]) > 0.05
    assert 2 <= int(np.sum(differ)) < 60  # at the depth edges only


def test_reflectance_bias_lengthens_dark_surfaces(tmp_path):
    plain, _ = _session(tmp_path / "a", LaserModel(divergence_increments=1.0), subrays=1)
    biased, _ = _session(tmp_path / "b", LaserModel(reflectance_bias_m=0.02), subrays=1)
    d = biased.views[0].ranges - plain.views[0].ranges
    ok = np.isfinite(d)
    assert np.all(d[ok] >= -1e-9) and np.all(d[ok] <= 0.02 + 1e-9) and np.max(d[ok]) > 0.005


def test_default_sessions_do_not_record_a_laser_model(tmp_path):
    _, ds = _session(tmp_path, LaserModel())
    assert "laser_model" not in ds.info.notes


def test_bad_laser_option_is_one_clear_error():
    with pytest.raises(ConfigError, match="--angle-jitter"):
        config_from_options(Morozov2024Stand(), angle_jitter=0.8)
    with pytest.raises(ConfigError, match="--edge-response"):
        config_from_options(Morozov2024Stand(), edge_response="loudest")

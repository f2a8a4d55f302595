"""The rotation error of a short straight run is the estimate's own, not an alignment artefact.

After an SE(3) Umeyama alignment the rotation about a straight drive's own line is
undetermined: a 10 s run once reported 165° for a 0.5° error (issue 23). The metric is
measured in the truth's frame instead (``stages.fuse.metrics``).
"""

from __future__ import annotations

import numpy as np
import pytest
from hybridnav.stages.fuse.metrics import evaluate, to_evo
from scipy.spatial.transform import Rotation


def _straight(n: int, rng: np.random.Generator, noise_m: float) -> tuple[np.ndarray, np.ndarray]:
    t_ns = np.arange(n, dtype=np.int64) * 100_000_000
    poses = np.tile(np.eye(4), (n, 1, 1))
    poses[:, 0, 3] = 0.8 * np.arange(n)  # 8 m/s along x, 10 Hz, a 0.1 mm weave
    poses[:, 1, 3] = 1e-4 * np.sin(np.arange(n) / 10.0)
    poses[:, :3, 3] += rng.normal(0.0, noise_m, (n, 3))
    return t_ns, poses


def test_rotation_error_of_a_straight_run_is_the_true_one() -> None:
    rng = np.random.default_rng(4)
    t_ns, truth = _straight(100, rng, 0.0)
    _, est = _straight(100, rng, 0.002)
    tilt = Rotation.from_euler("x", 0.5, degrees=True).as_matrix()
    est[:, :3, :3] = tilt @ est[:, :3, :3]
    errors = evaluate("fused", to_evo(t_ns, truth, "gt"), to_evo(t_ns, est, "fused"), gauge=True)
    assert errors is not None
    assert errors.summary["rotation_deg"]["max"] == pytest.approx(0.5, abs=1e-6)
    assert errors.summary["ate_se3"]["rmse"] < 0.005


def test_collinear_positions_do_not_break_the_alignment() -> None:
    """Exactly collinear positions leave Umeyama degenerate: the gauge frame stands in."""
    rng = np.random.default_rng(5)
    t_ns, truth = _straight(50, rng, 0.0)
    truth[:, 1, 3] = 0.0
    est = truth.copy()
    est[:, 1, 3] += 0.01
    errors = evaluate("fused", to_evo(t_ns, truth, "gt"), to_evo(t_ns, est, "fused"), gauge=False)
    assert errors is not None
    assert errors.summary["ate_se3"]["rmse"] == pytest.approx(0.01)

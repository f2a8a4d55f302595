"""Camera factors from tracks (``visual.py``): what a smart factor lets in."""

from __future__ import annotations

import gtsam
import numpy as np
import pytest
from gtsam.symbol_shorthand import X
from hybridnav.datasets.sensors import CameraConfig
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.graph import FusionGraph
from hybridnav.stages.fuse.tracks import Track
from hybridnav.stages.fuse.visual import VisualFactors

T_B_C = np.array([[0.0, 0.0, 1.0, 0.3], [-1.0, 0.0, 0.0, 0.0], [0.0, -1.0, 0.0, 0.5], [0, 0, 0, 1]])
"""The simulated rig's camera: looking along the body's x axis."""
CAMERA = CameraConfig(
    resolution=(512, 384), intrinsics=(375.0, 375.0, 255.5, 191.5), rate_hz=10.0, T_BS=T_B_C
)
POINT_W = np.array([25.0, 3.0, 2.0])


def _smart_error(miss_px: float, outlier_px: float) -> float:
    """The error, at the true poses, of the smart factor of one track seen from five
    keyframes 1 m apart, its third view ``miss_px`` off the point's projection (feature σ
    7 px, the default)."""
    config = FuseConfig(hybrid={"bearing_sigma_px": 7.0, "smart_outlier_px": outlier_px})
    visual = VisualFactors(CAMERA, T_B_C, 0.01, config)
    graph = FusionGraph(keep_full=True)
    track = Track(0, np.zeros(2))
    values = gtsam.Values()
    for k in range(6):
        pose = gtsam.Pose3(gtsam.Rot3(), np.array([float(k), 0.0, 0.0]))
        if k < 5:
            values.insert(X(k), pose)
            camera = gtsam.PinholeCameraCal3_S2(pose.compose(gtsam.Pose3(T_B_C)), visual.K)
            track.uv = camera.project(POINT_W) + (np.array([miss_px, 0.0]) if k == 2 else 0.0)
        seen, ended = ([track], []) if k < 5 else ([], [track])
        visual.keyframe(k, k * 500_000_000, seen, ended, None, pose, graph)
    assert graph.added["smart"] == 1
    return graph.full.at(0).error(values)


def test_a_track_that_misses_a_view_by_more_than_smart_outlier_px_adds_nothing():
    """A track 40 px off in one view is a slid feature (its triangulated point then misses
    that view by more than 24 px): the smart factor ignores it at the default, whatever the
    feature σ.  At 8 σ (56 px for 7 px) such tracks got in, and the 5-minute urban session
    without scan matching drifted 4.2 m (README).  A 10 px miss is still used."""
    assert _smart_error(0.0, 24.0) == pytest.approx(0.0, abs=1e-9)
    assert _smart_error(10.0, 24.0) > 0.5
    for miss in (40.0, 60.0):
        assert _smart_error(miss, 24.0) == 0.0
        assert _smart_error(miss, 56.0) > 10.0

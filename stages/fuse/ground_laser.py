"""The ground laser: a second, vertical laser's ground line and facades, keyframe by keyframe.

Its scan nearest the keyframe (de-skewed to it) gives the ground line under the
body (``ground.py``) and, where the horizontal laser's scan sees them too, the
facades both cut (``facades.py``).
"""

from __future__ import annotations

import gtsam
import numpy as np
from gtsam.symbol_shorthand import X
from hybridnav.datasets.sensors import LaserConfig
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.facades import facade_factor, facade_lines
from hybridnav.stages.fuse.graph import FusionGraph
from hybridnav.stages.fuse.ground import GroundPlanes, fit_ground_line
from hybridnav.stages.fuse.laser import DeskewedScan, ScanCursor, nearest_deskewed
from hybridnav.stages.fuse.motion import MotionModel


class GroundLaser:
    """Ground and facade factors from the laser at ``T_B_G`` (range noise ``sigma``)."""

    def __init__(
        self, cursor: ScanCursor, sigma: float, T_B_G: np.ndarray, config: FuseConfig
    ) -> None:
        self.cursor, self.sigma, self.T_B_G, self.config = cursor, sigma, T_B_G, config
        self.planes = GroundPlanes(config.ground)

    def on_keyframe(
        self,
        k: int,
        t_ns: int,
        motion: MotionModel,
        pose_k: gtsam.Pose3,
        graph: FusionGraph,
        horizontal: DeskewedScan | None,
        T_B_L: np.ndarray | None,
        laser: LaserConfig | None,
    ) -> None:
        """The ground line under the body, and the facades the vertical laser cuts where the
        horizontal laser (``horizontal``, at ``T_B_L``) sees them too."""
        tolerance = round(self.config.hybrid.max_scan_image_offset_s * 1e9)
        scan = nearest_deskewed(self.cursor, self.T_B_G, t_ns, motion, tolerance)
        if scan is None:
            graph.skip("ground", "no ground-laser scan near the keyframe time")
            return
        R_W_B = pose_k.rotation().matrix()
        if self.config.factors.facades and horizontal is not None:
            assert T_B_L is not None and laser is not None
            settings = self.config.facades
            lines = facade_lines(
                scan.points_L,
                self.T_B_G,
                horizontal.points_L,
                T_B_L,
                R_W_B,
                max(self.sigma, laser.range_sigma),
                settings,
            )
            for facade in lines:
                graph.add("facade", facade_factor(X(k), facade, settings.huber_k))
            if not lines:
                graph.skip("facade", "no facade seen by both lasers")
        line = fit_ground_line(scan.points_L, self.T_B_G, R_W_B, self.sigma, self.config.ground)
        if isinstance(line, str):
            graph.skip("ground", line)
            return
        self.planes.observe(k, t_ns, pose_k, line, graph)

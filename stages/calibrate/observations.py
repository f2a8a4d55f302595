"""What one calibration view yields: the target seen by the camera and the stand seen by the laser.

Frozen dataclasses shared by every part of the stage.  Image positions are
*undistorted* pixels (the camera's distortion is removed once, where points
are detected), so everything downstream uses the pinhole ``K`` alone.
Laser quantities live in the scan plane of frame L (x, y; z_L = 0).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np


class Rejected(Exception):  # noqa: N818 - a view outcome, not an error of the program
    """A view cannot be used; the message is the reason written to ``calibration_views.csv``."""


@dataclass(frozen=True)
class TargetObservation:
    """The calibration target in one image: known points in O and where they were seen."""

    points_O: np.ndarray
    """(N, 3) target points in the stand frame (ring centres or chessboard corners, x = 0)."""
    points_px: np.ndarray
    """(N, 2) their detected positions, undistorted pixels."""
    T_C_O: np.ndarray
    """Stand pose from the points and the intrinsics (PnP, refined)."""
    H: np.ndarray
    """Paper eq. 8: homography from (y, z, 1) on the plane x = 0 to undistorted pixels."""
    reproj_rms_px: float
    """RMS of the point residuals of the pose fit."""
    fit_rms_px: np.ndarray = field(default_factory=lambda: np.zeros(0))
    """Per point detection residual (ring: ellipse-fit RMS of its two contours), pixels."""


@dataclass(frozen=True)
class Edge:
    """A depth discontinuity of the stand in the scan: where a plate ends.

    The bearing is read at sub-beam resolution from the mixed return that
    straddles the edge (its range between the near and the far surface tells
    which fraction of the beam's footprint the near plate covers); without
    one, the edge lies halfway between the last near and the first far beam.
    """

    bearing: float
    """Angle of the edge in the scan (rad, ROS convention)."""
    sigma: float
    """1-sigma of ``bearing`` (rad)."""
    point_L: np.ndarray
    """(2,) the edge point on the near plate's fitted line (x, y in L)."""
    mixed: bool
    """True when a mixed return gave the sub-beam position."""
    outward: float = 0.0
    """Bearing change of one angle increment away from the near plate (rad, signed; 0
    unknown): a laser that reads every edge too far out (first echo) shifts it this way."""
    transition_beams: int | None = None
    """Beams whose range lies clearly between the near and the far surface (more than 3σ
    from both) at a clear jump; ``None`` when nothing was seen behind the edge.  The
    evidence of what the laser does at depth edges (``edge_response.py``)."""


@dataclass(frozen=True)
class PlateSegment:
    """The beams of one scan that hit one plate, away from its edges."""

    label: str
    """``front``, ``back`` or ``board``."""
    angles: np.ndarray
    """(M,) beam angles (rad)."""
    ranges: np.ndarray
    """(M,) ranges (m), averaged over the view's scans."""
    sigma: np.ndarray
    """(M,) 1-sigma of each range (m)."""
    normal: np.ndarray
    """(2,) unit normal of the fitted line ``normal · p = offset`` in the scan plane."""
    offset: float

    @property
    def points_L(self) -> np.ndarray:
        """(M, 3) points in L (z = 0)."""
        return np.column_stack(
            [
                self.ranges * np.cos(self.angles),
                self.ranges * np.sin(self.angles),
                np.zeros(len(self.angles)),
            ]
        )


@dataclass(frozen=True)
class LaserObservation:
    """The stand (or board) found in one view's scans."""

    segments: dict[str, PlateSegment]
    """Plate segments by label."""
    edges: dict[str, Edge]
    """Edges by name: ``p2``, ``p3``, ``p4`` (stands), ``left``, ``right`` (board)."""
    n_scans: int
    """Scans averaged into the view."""
    p1: np.ndarray | None = None
    """(2,) nearest background return outside p2 (paper's p1), when there is one."""
    p5: np.ndarray | None = None
    """(2,) nearest background return outside p4 (or p3 on hoang2014)."""

    def feature(self, name: str) -> np.ndarray:
        """(2,) the edge point ``name`` in the scan plane."""
        return self.edges[name].point_L


@dataclass(frozen=True)
class View:
    """One calibration view: a camera frame and the outcome of detecting the stand in it."""

    t_ns: int
    index: int
    n_scans: int
    target: TargetObservation | None = None
    laser: LaserObservation | None = None
    reason: str | None = None
    """Why the view was rejected before any estimate (``None`` when it is valid)."""

    @property
    def valid(self) -> bool:
        return self.reason is None and self.target is not None and self.laser is not None

"""Configuration of the calibrate stage (section ``calibrate:`` of a run config).

Every threshold has a default that works on the simulated rig and on the real
recording; the noise of the laser comes from ``scan0/sensor.yaml``
(``range_sigma``), the numbers here are tolerances, robust-loss scales and
the few noise figures that no sensor file states.
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field

Method = Literal["paper", "hoang", "checkerboard", "joint"]
METHODS: tuple[Method, ...] = ("paper", "hoang", "checkerboard", "joint")


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", use_attribute_docstrings=True)


class RingSettings(_Section):
    """Detection of the four concentric ring markers."""

    threshold_block_frac: float = Field(0.06, gt=0.0, lt=1.0)
    """Block of the adaptive threshold as a fraction of the image width (made odd, ≥ 11 px)."""
    threshold_offsets: tuple[float, ...] = (7.0, 30.0)
    """Grey levels a pixel must lie below its neighbourhood mean to count as black, one
    thresholding pass per value (low contrast; rings on tabs darker than their surround)."""
    midrange_threshold: bool = True
    """Also threshold one third of the way from the local minimum to the local maximum
    (after Bernsen), which separates a ring from a tab the lighting leaves darker than
    the scene around it."""
    min_radius_px: float = Field(4.0, gt=0.0)
    """Smallest inner-contour semi-axis kept (pixels)."""
    centre_tol: float = Field(0.12, gt=0.0)
    """Paper's test: outer and inner ellipse centres may differ by this fraction of the
    inner semi-minor axis."""
    axis_ratio_tol: float = Field(0.12, gt=0.0)
    """Paper's test: the outer and inner axis ratios (minor/major) may differ by this much."""
    size_ratio_tol: float = Field(0.25, gt=0.0)
    """The outer/inner size ratio may differ from ``r_out / r_in`` by this fraction."""
    layout_tol: float = Field(0.25, gt=0.0)
    """Largest relative difference between a ring's size in the image and the size the
    four-ring homography predicts for it (rejects clutter taken for a ring)."""
    edge_samples: int = Field(90, ge=16)
    """Rays along which the sub-pixel edge of each contour is located."""


class LaserSettings(_Section):
    """Segmentation of a scan and extraction of the stand's feature points."""

    breakpoint_lambda_deg: float = Field(10.0, gt=0.0, lt=90.0)
    """Borges–Aldon adaptive breakpoint: the incidence angle below which a surface is taken
    to end (the smaller, the steeper a surface may be before it is split)."""
    breakpoint_sigma: float = Field(4.0, gt=0.0)
    """Noise multiples added to the adaptive breakpoint distance."""
    split_sigma: float = Field(4.0, gt=0.0)
    """Split-and-merge: a point farther than this many sigma (and ``split_min_m``) from a
    segment's line splits it."""
    split_min_m: float = Field(0.004, ge=0.0)
    """Floor of the split distance (m): models, mixed returns and flat-but-rough surfaces."""
    min_points: int = Field(5, ge=3)
    """Fewest beams of a plate segment."""
    parallel_tol_deg: float = Field(6.0, gt=0.0)
    """Front and back plate segments must be parallel within this angle (morozov2024)."""
    edge_model: Literal["auto", "beam_centre", "mixed_fraction", "interval"] = "auto"
    """How an edge's bearing is read at a jump (``edges.py``): ``auto`` chooses per session
    from what the scans show at depth edges (``edge_response.py``; decision record
    ``docs/decisions/22-edge-model-from-data.md``); ``mixed_fraction`` the range-weighted
    fraction of the footprint on the plate (sub-beam, biased by unequal reflectances);
    ``beam_centre`` the centre of the mixed beam; ``interval`` the middle between the last
    beam on the plate and the first beyond it (lasers with pure returns)."""
    beam_footprint: float = Field(1.0, gt=0.0)
    """Width of a beam's footprint in angle increments; the edge model assumes a uniform
    energy profile over it when it reads an edge position from a mixed return."""
    edge_model_sigma: float = Field(0.2, ge=0.0)
    """Model error of a mixed-fraction edge position, in angle increments: the beam's energy
    profile and, mostly, unequal reflectances of the two surfaces (on the simulator, biases of
    0.1–0.17 increments; docs/decisions/005-edge-model-mixed-fraction.md)."""
    max_sensor_offset_m: float = Field(0.6, gt=0.0)
    """Without a nominal ``T_BS``, a plate segment's distance from the laser may differ from
    the plate's distance from the camera by at most this much."""
    nominal_plane_tol_m: float = Field(0.25, gt=0.0)
    """With a nominal ``T_BS``, a plate segment may lie this far from the plate's plane and
    outside its outline (90th percentile of its points)."""
    estimate_plane_tol_m: float = Field(0.06, gt=0.0)
    """The same, once a first estimate of ``T_CL`` guides the second search."""
    estimate_edge_tol_m: float = Field(0.03, gt=0.0)
    """With a first estimate, an edge point may lie this far from the stand edge (the
    segment between its corners) it is named after."""


class JointSettings(_Section):
    """The joint refinement over every view."""

    loss: Literal["linear", "huber", "soft_l1", "cauchy"] = "huber"
    """Robust loss of ``scipy.optimize.least_squares`` on whitened residuals."""
    loss_scale: float = Field(3.0, gt=0.0)
    """Whitened residual at which the robust loss starts to down-weight (sigmas)."""
    edges: bool = True
    """Use the plate edges (p2, p3, p4 bearings): they fix the laser's out-of-plane axis."""
    board_edges: bool = False
    """Use the chessboard's left/right outline as edges; off by default because the physical
    ``board_size`` of a home-made board is rarely known to the millimetre."""
    edge_offset: bool = True
    """With the ``interval`` edge model (pure returns), estimate one bearing offset of every
    edge (outward from its plate) for the session: where inside a beam's footprint an echo
    laser switches from the plate to the background (first echo, last echo) is a property
    of the laser that the scans alone do not show; its uncertainty enters the covariance of
    ``T_CL`` (``docs/decisions/22-edge-model-from-data.md``)."""
    edge_offset_prior: float = Field(0.5, gt=0.0)
    """Prior σ of that offset in footprints: a first or last echo moves an edge by up to
    half a footprint."""
    ring_sigma_px: float | None = Field(None, gt=0.0)
    """Pixel noise of a ring centre or chessboard corner; ``None`` estimates it from the
    per-view pose fits."""
    warn_rotation_sigma_deg: float = Field(0.2, gt=0.0)
    """A rotation direction of ``T_CL`` with a larger 1-sigma is reported as poorly
    constrained."""
    warn_translation_sigma_mm: float = Field(5.0, gt=0.0)
    """A translation direction of ``T_CL`` with a larger 1-sigma is reported as poorly
    constrained."""


# --- calib-rig (issue 27): priors of unobservable directions and the board segment choice ---


class PriorSettings(_Section):
    """What holds the directions of ``T_CL`` that the views leave unobservable
    (docs/decisions/27-observability-priors.md)."""

    nominal_rotation_sigma_deg: float = Field(5.0, gt=0.0)
    """1-sigma of the nominal mounting (``T_BS``) as a prior on each rotation axis."""
    nominal_translation_sigma_m: float = Field(0.05, gt=0.0)
    """1-sigma of the nominal mounting as a prior on each translation axis."""
    level_laser: bool = True
    """Without ``T_BS``, when every board shares one vertical (boards standing on the floor,
    turned about the vertical): assume the scan plane is level, i.e. perpendicular to that
    vertical (a planar robot's laser).  Off: such sessions fail, naming what is missing."""
    level_sigma_deg: float = Field(2.0, gt=0.0)
    """1-sigma of the level-laser assumption on the laser's roll and pitch."""
    laser_height_m: float | None = None
    """Measured height of the laser's scan plane above the camera's centre (m, along the
    vertical, positive up), the direction vertical boards never observe."""
    laser_height_sigma_m: float = Field(0.005, gt=0.0)
    """1-sigma of ``laser_height_m``."""
    unknown_height_sigma_m: float = Field(0.3, gt=0.0)
    """Without ``laser_height_m``, an unobservable height is held at 0 with this 1-sigma
    (and the report says it was not determined)."""
    free_rotation_sigma_deg: float = Field(10.0, gt=0.0)
    """Scale against which a direction without any prior is judged observable (rotation)."""
    free_translation_sigma_m: float = Field(0.2, gt=0.0)
    """The same for a translation direction without any prior."""
    range_scale_sigma: float = Field(0.03, gt=0.0)
    """Prior 1-sigma of the laser/camera range scale (1 = the laser's ranges agree with the
    camera's board distances; datasheets give ±1–3 %), the scale against which the data's
    σ of an estimated scale is judged."""
    fit_range_scale: bool = True
    """Estimate a global range scale between laser and camera (laser range calibration or a
    wrong square size) instead of letting a rotation absorb it."""
    range_scale_confidence: float = Field(0.95, gt=0.5, lt=1.0)
    """Confidence of the view-level F-test that must find a range scale other than 1 before
    it is estimated (otherwise it stays 1 and the test is reported)."""
    observable_ratio: float = Field(2.0, gt=1.0)
    """A direction comes from the data when the data alone give it a 1-sigma at most the
    prior's divided by this; otherwise the prior holds it (and the report says so)."""


class ConsensusSettings(_Section):
    """The choice of each view's board segment across views (``board_consensus.py``,
    docs/decisions/27-board-consensus.md)."""

    hypothesis_tol_m: float = Field(0.06, gt=0.0)
    """A candidate segment agrees with a hypothesis of ``T_CL`` when its ends and middle lie
    this close to the board line the hypothesis predicts (before the range scale is fitted:
    a 5 % scale error is 50 mm at 1 m)."""
    accept_tol_m: float = Field(0.015, gt=0.0)
    """After the fit, a view's board segment must lie this close (RMS) to its board plane,
    or ``outlier_sigma`` robust sigmas of the others if that is larger."""
    max_candidates: int = Field(8, ge=1)
    """Candidate segments per view kept for the hypotheses (best placement score first)."""
    max_hypotheses: int = Field(4000, ge=10)
    """View pairs × candidates tried at most (sampled with ``seed`` beyond that)."""
    degenerate_spread_deg: float = Field(5.0, gt=0.0)
    """Board normals whose RMS angle out of a common plane is below this share one vertical
    (every board upright, turned only about the vertical)."""


class CornerSettings(_Section):
    """The X-junction test of chessboard corners (``checkerboard_corners.py``,
    docs/decisions/27-x-junction-corners.md)."""

    ring_radius: float = Field(0.5, gt=0.0, lt=1.0)
    """Radius of the grey-level ring sampled around each corner, in square sizes."""
    min_symmetry: float = Field(0.8, ge=-1.0, le=1.0)
    """Least correlation of the ring with itself turned by 180°: an X-junction is point
    symmetric (≈ 1); a corner beside a marker, a glare or an occluder is not."""
    max_quarter: float = Field(-0.3, ge=-1.0, le=1.0)
    """Largest correlation of the ring with itself turned by 90°: an X-junction's
    quadrants alternate (≈ −1)."""
    min_kept_fraction: float = Field(0.5, gt=0.0, le=1.0)
    """A grid keeping fewer of its corners than this is refused as a whole."""


class CalibrateConfig(_Section):
    """How ``T_CL`` is found on a calibration session."""

    method: Method | Literal["all"] = "all"
    """``paper``, ``hoang``, ``checkerboard``, ``joint`` or ``all`` (every method that applies
    to the session's stand); ``calibration.yaml`` holds the joint result when it ran
    (docs/decisions/006-joint-refinement-is-the-reported-estimate.md)."""
    camera: str = "cam0"
    """Camera of the hybrid sensor."""
    laser: str = "scan0"
    """Laser of the hybrid sensor."""
    min_views: int = Field(4, ge=1)
    """Fewest accepted views a method needs; fewer is a ``CalibrationError``."""
    outlier_sigma: float = Field(5.0, gt=0.0)
    """A view whose residual (robust z-score against the other views) exceeds this is
    rejected as an outlier and the estimate is recomputed."""
    alpha_ambiguity: float = Field(3.0, gt=1.0)
    """Paper eq. 5: a view whose two roots of α fit the consensus ``T_CL`` within this
    factor of each other (and differ by more than the noise) is reported ambiguous and not
    used (docs/decisions/003-alpha-root-chosen-by-one-T_CL.md)."""
    paper_p34: Literal["along_line", "euclidean"] = "along_line"
    """Paper eq. 2: p34 measured along the laser line (default; the plates' step d is not
    part of the square's flat geometry) or literally as ‖p3 − p4‖ (eq. 1), which biases p_B3
    by centimetres (docs/decisions/002-paper-p34-along-the-laser-line.md)."""
    use_nominal: bool = True
    """Use the laser's nominal ``T_BS`` (when present) to pick the laser segments and the
    root of α; never as the answer."""
    chessboard_exhaustive: bool = False
    """Fall back to OpenCV's exhaustive chessboard search (finds boards the quick detectors
    miss, at seconds per image without a board)."""
    rings: RingSettings = RingSettings()
    laser_settings: LaserSettings = LaserSettings()
    joint: JointSettings = JointSettings()
    priors: PriorSettings = PriorSettings()
    consensus: ConsensusSettings = ConsensusSettings()
    corners: CornerSettings = CornerSettings()
    overlays: bool = True
    """Write ``overlays/<t_ns>.png``: laser points projected through the estimate."""
    overlay_scale: float = Field(0.5, gt=0.0, le=1.0)
    """Size of the overlay images relative to the camera's (0.5: a quarter of the pixels,
    four times faster to write; 1: full resolution)."""
    bootstrap: int = Field(20, ge=0)
    """Bootstrap resamples of the accepted views (joint, or the chosen method): their spread
    of ``T_CL`` goes into ``calibrate_metrics.json`` and, where it exceeds the method's own
    σ, into the reported covariance (``honest_sigma.py``,
    ``docs/decisions/22-honest-sigma.md``); 0 = none (the formal covariance unchecked)."""
    seed: int = 0
    """Seed of the bootstrap resampling (outputs stay byte-identical for the same inputs)."""

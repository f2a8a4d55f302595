"""Configuration of the fuse stage: which factors, their noise, the solver.

Every field has a default that works on the simulated rig and on the real
recordings; a run config overrides only what it names (``fuse:`` section).
Noise figures of the IMU come from ``imu0/sensor.yaml`` and those of the laser
from ``scan0/sensor.yaml``; the numbers here are only scales and the noise of
things no sensor file states (pixel noise, GNSS noise when the data is silent).
"""

from __future__ import annotations

from typing import Literal

from pydantic import BaseModel, ConfigDict, Field, PositiveFloat, model_validator


class _Section(BaseModel):
    model_config = ConfigDict(frozen=True, extra="forbid", use_attribute_docstrings=True)


class FactorSwitches(_Section):
    """Which factor types enter the graph; a type the data cannot supply is skipped with a note."""

    imu: bool = True
    """CombinedImuFactor between consecutive keyframes (pose, velocity and bias keys)."""
    hybrid: bool = True
    """Camera bearing + laser range to one landmark, through the body→camera extrinsic."""
    bearing: bool = True
    """Camera-only bearings: projection factors to hybrid landmarks off the laser line and
    smart projection factors for features that never touch it."""
    scan_matching: bool = True
    """Laser scan-to-scan ICP between consecutive keyframes as between-pose factors."""
    gnss: bool = True
    """GNSS position factors (GPSFactor), when the dataset has fixes."""
    ground: bool = True
    """The ground line a vertical laser sees under the body, on a plane landmark: height,
    and tilt across the scan, which the horizontal laser cannot see (skipped with a note
    when the dataset has no second laser with a ``T_BS``, and per keyframe, counted, when
    too few of its beams point at the ground)."""
    facades: bool = True
    """The facades beside the body as both lasers cut them: the vertical laser's line lies
    in the wall the horizontal laser's line runs along, which measures the roll
    (``facades.py``; needs the vertical laser of ``ground``).  See
    docs/decisions/021-facade-factors-for-the-roll.md."""


class ImuSettings(_Section):
    """How the IMU's noise model of ``sensor.yaml`` enters the preintegration."""

    noise_scale: float = Field(1.0, gt=0.0)
    """Multiplies the white-noise densities (1 = as ``sensor.yaml`` states)."""
    random_walk_scale: float = Field(1.0, gt=0.0)
    """Multiplies the bias random-walk densities."""
    integration_sigma: float = Field(1e-4, ge=0.0)
    """Continuous-time position integration noise (m/√s), GTSAM's ``integrationCovariance``."""
    max_gap_s: float = Field(0.05, gt=0.0)
    """An interval between IMU samples longer than this is a gap: it is bridged by
    interpolating between the samples around it, its keyframe interval's noise inflated by
    ``gap_noise_scale``, and counted."""
    gap_noise_scale: float = Field(30.0, ge=1.0)
    """Noise inflation applied to the whole keyframe interval that contains an IMU gap."""


class InitSettings(_Section):
    """Initial state of the first keyframe, from whatever the first seconds give.

    In order (``initialise.py``, decision 21): a standstill of ``window_s`` starting
    within ``static_search_s`` (roll, pitch and gyro bias there, carried back to the first
    keyframe by the IMU); else the joint laser + IMU solve over ``dynamic_window_s``
    (velocity, roll, pitch, bias) when its quality passes; else the mean specific force
    with loose priors.  Yaw is zero (the world frame is defined by the initial heading)
    unless GNSS gives the direction of travel.
    """

    window_s: float = Field(1.0, gt=0.0)
    """Length of the IMU window used for gravity alignment."""
    world_frame: Literal["auto", "gravity", "groundtruth"] = "auto"
    """``gravity``: yaw 0 at the origin; ``groundtruth``: the yaw and position of the
    truth's first pose (only the gauge, nothing observable), so outputs share the truth's
    frame; ``auto``: groundtruth when the dataset has one and no GNSS fixes the frame."""
    static_gyro_rad_s: float = Field(0.02, gt=0.0)
    """Standstill test: largest allowed standard deviation of the gyro norm (rad/s)."""
    static_accel_m_s2: float = Field(0.3, gt=0.0)
    """Standstill test: largest allowed standard deviation of the accelerometer norm (m/s²)."""
    tilt_sigma_rad: float = Field(0.02, gt=0.0)
    """Prior sigma of the initial roll and pitch (gravity alignment error, accel bias)."""
    tilt_sigma_moving_rad: float = Field(0.3, gt=0.0)
    """Prior sigma of the initial roll and pitch when the window is not static."""
    yaw_sigma_rad: float = Field(1e-4, gt=0.0)
    """Prior sigma of the initial yaw; tight, because yaw = 0 defines the world frame."""
    yaw_sigma_gnss_rad: float = Field(0.2, gt=0.0)
    """Prior sigma of the initial yaw from the GNSS/IMU alignment."""
    tilt_sigma_gnss_rad: float = Field(0.05, gt=0.0)
    """Prior sigma of the initial roll and pitch from the GNSS/IMU alignment."""
    yaw_sigma_unknown_rad: float = Field(3.0, gt=0.0)
    """Prior sigma of the initial yaw when GNSS is used but the alignment failed."""
    position_sigma_unknown_m: float = Field(100.0, gt=0.0)
    """Prior sigma of the initial position when GNSS is used but the alignment failed."""
    gnss_window_s: float = Field(10.0, gt=0.0)
    """The used GNSS fixes of the first this many seconds enter the GNSS/IMU alignment
    (at least four are needed)."""
    alignment_max_residual_m: float = Field(1.0, gt=0.0)
    """The GNSS/IMU alignment is refused when its RMS residual exceeds this."""
    position_sigma_m: float = Field(1e-3, gt=0.0)
    """Prior sigma of the initial position (the origin, or the first GNSS fix: then its noise)."""
    velocity_sigma_static: float = Field(0.01, gt=0.0)
    """Prior sigma of the zero initial velocity when the window is static (m/s)."""
    velocity_sigma_moving: float = Field(10.0, gt=0.0)
    """Prior sigma of the initial velocity when the window is not static (m/s)."""
    static_search_s: float = Field(10.0, ge=0.0)
    """A standstill starting up to this long after the first keyframe is used (0: only one at
    the start); further away, the IMU's drift over the carry-back outweighs it (decision 21)."""
    static_laser_speed_m_s: float = Field(0.1, gt=0.0)
    """A standstill the IMU reports is refused when consecutive laser scans in its window
    show more than this speed (a steady drive or gentle braking reads like rest to the IMU's
    test, not to a laser; 1 cm ranges give ICP about 2 mm per 25 ms scan pair)."""
    dynamic_window_s: float = Field(3.0, gt=0.0)
    """Seconds of laser scans and IMU data in the initialisation in motion."""
    dynamic_min_match_share: float = Field(0.8, gt=0.0, le=1.0)
    """The initialisation in motion needs this share of its consecutive scan matches."""
    dynamic_max_tilt_sigma_rad: float = Field(0.035, gt=0.0)
    """... and roll/pitch determined to this σ (an accelerometer bias of ``accel_bias_sigma``
    alone allows ``accel_bias_sigma / g``: 0.01 rad by default)."""
    dynamic_max_speed_sigma: float = Field(0.2, gt=0.0)
    """... and the initial velocity determined to this σ (m/s)."""
    dynamic_max_chi2_per_dof: float = Field(20.0, gt=0.0)
    """... and IMU and laser residuals at most this many times their noise (squared, per
    dimension): more means they disagree (a wrong extrinsic, swapped axes)."""
    dynamic_prior_inflation: float = Field(3.0, ge=1.0)
    """The graph's prior on the solved state is its marginal σ times this (the short window's
    residual correlations make the marginal optimistic)."""
    velocity_sigma_gnss: float = Field(1.0, gt=0.0)
    """Prior sigma of the initial velocity taken from GNSS fixes (m/s)."""
    accel_bias_sigma: float = Field(0.1, gt=0.0)
    """Prior sigma of the initial accelerometer bias (m/s²) around zero."""
    gyro_bias_sigma: float = Field(5e-3, gt=0.0)
    """Prior sigma of the initial gyro bias (rad/s) around the static-window mean, or zero."""


class GnssSettings(_Section):
    """GNSS position factors and simulated outages."""

    every: int = Field(1, ge=1)
    """Use every n-th fix as a factor (the others stay out of the graph, for evaluation)."""
    sigma_m: float = Field(1.0, gt=0.0)
    """Per-axis sigma of a fix when the data does not state one."""
    huber_k: float | None = Field(3.0, gt=0.0)
    """Huber threshold (in sigmas) of the robust GNSS noise; ``None`` = plain Gaussian."""
    outages: tuple[tuple[float, float], ...] = ()
    """Windows ``(start_s, end_s)``, seconds after the session start, whose fixes are dropped."""
    time_tolerance_s: float = Field(0.02, gt=0.0)
    """A fix this close to a keyframe is attached to it; otherwise it gets its own keyframe."""


class HybridSettings(_Section):
    """The hybrid bearing–range factor and camera bearings."""

    bearing_sigma_px: float = Field(7.0, gt=0.0)
    """Feature position sigma in pixels (turned into radians with the focal length).  Not
    the tracker's noise (about 1 px RMS): the weight of the camera against the IMU in the
    one direction nothing else holds on a straight drive, the tilt, which a too-confident
    camera turns into a slope of the trajectory.  See
    docs/decisions/017-camera-bearings-7px-smart-outliers-24px.md."""
    smart_outlier_px: float = Field(24.0, gt=0.0)
    """A camera-only track whose triangulated point misses one of its views by more than
    this adds nothing (GTSAM's dynamic outlier rejection of the smart factor).  In pixels,
    not in ``bearing_sigma_px``, so that a looser feature sigma does not let gross misses
    in.  See docs/decisions/017-camera-bearings-7px-smart-outliers-24px.md."""
    range_sigma_m: float | None = Field(None, gt=0.0)
    """Range noise; ``None`` = the laser's ``range_sigma`` times ``range_sigma_scale``."""
    range_sigma_scale: float = Field(2.0, gt=0.0)
    """Inflation of the laser's range noise for the interpolation along the line."""
    line_tolerance_px: float = Field(0.75, gt=0.0)
    """A feature closer than this to the projected laser line gets a laser range.  A
    feature off the line looks at a point off the laser plane, whose range differs from
    the laser's by an amount the range σ does not model.  See
    docs/decisions/016-feature-noise-and-line-tolerance.md."""
    max_range_jump_m: float = Field(0.2, gt=0.0)
    """No range across a depth discontinuity: neighbouring beams must differ less than this."""
    huber_k: float = Field(1.345, gt=0.0)
    """Huber threshold (in sigmas) of the robust hybrid and bearing noise."""
    gate_m: float = Field(0.3, gt=0.0)
    """A range further than this from its landmark's predicted range is refused (counted):
    the sign of a scan–image time offset or a wrong match."""
    max_scan_image_offset_s: float = Field(0.03, gt=0.0)
    """Largest time between an image and the scan projected into it."""


class FrontendSettings(_Section):
    """Image features: corners tracked with pyramidal KLT, outliers removed by RANSAC."""

    max_features: int = Field(80, ge=8)
    """Corners kept per image (new ones detected where tracks are missing)."""
    line_band_px: int = Field(6, ge=1)
    """Half-height of the band around the projected laser line where corners are sought first."""
    min_distance_px: int = Field(12, ge=1)
    """Minimum distance between corners."""
    klt_window: int = Field(15, ge=5)
    """KLT window size (pixels)."""
    klt_levels: int = Field(3, ge=0)
    """KLT pyramid levels."""
    ransac_px: float = Field(1.5, gt=0.0)
    """RANSAC threshold (pixels) of the essential-matrix outlier test."""
    min_track_views: int = Field(4, ge=2)
    """Camera-only tracks shorter than this add no factor."""
    max_track_views: int = Field(10, ge=3)
    """A camera-only track is closed (its smart factor added) after this many keyframes."""
    min_smart_baseline_m: float = Field(0.3, ge=0.0)
    """A camera-only track whose camera centres span less than this adds no smart factor
    (no parallax: at a stop)."""


class ScanMatchSettings(_Section):
    """Scan-to-scan ICP between keyframes (open3d, point-to-plane on 2D scans lifted to 3D)."""

    max_correspondence_m: tuple[PositiveFloat, ...] = Field((0.2, 0.5), min_length=1)
    """ICP correspondence distances, tried in turn from the predicted motion until a match
    is accepted.  Fine first: the IMU predicts 0.5 s of motion to about a centimetre, and
    a wide gate pairs points across edges and lets ICP slide along a street onto an alias.
    The wide gate is the fallback for a poor prediction.  See
    docs/decisions/010-icp-gate-0.2m-then-0.5m.md."""
    prediction_gate_chi2: float | None = Field(9.21, gt=0.0)
    """A match whose horizontal correction of the IMU-predicted motion has a squared
    Mahalanobis distance above this is refused as a slide onto an alias along a street
    (``scanmatch.prediction_chi2``: ICP's covariance plus the previous keyframe's velocity
    covariance over the interval; None: no gate).  9.21 is χ²(2) at 99 %.  The velocity
    covariance grows when matches are refused, so the gate widens where the prediction is
    poor.  See docs/decisions/011-prediction-gate-on-every-scan-match.md."""
    max_iterations: int = Field(30, ge=1)
    """ICP iterations."""
    robust_kernel_m: PositiveFloat | None = 0.01
    """Scale of a Cauchy kernel on ICP's point-to-plane residuals, in a second ICP from
    the least-squares match (None: least squares only); the same weights enter the
    information.  A pair more than a few centimetres off is a point matched to the wrong
    surface, and in least squares these pull the match along the street at speed.  Least
    squares runs first, because its basin is wider.  0.01 is the laser's range σ.  See
    docs/decisions/012-cauchy-icp-and-yaw-weighting.md."""
    min_fitness: float = Field(0.4, gt=0.0, le=1.0)
    """Fraction of points with a correspondence below which the match is rejected.  At
    speed a scan can share under half its points with the previous one even at the true
    motion, and a refused match leaves the heading to the gyro; a slide onto an alias is
    the prediction gate's to refuse.  See docs/decisions/014-icp-min-fitness-0.4.md."""
    min_points: int = Field(50, ge=10)
    """Scans with fewer valid points are not matched."""
    information_scale: float = Field(0.1, gt=0.0)
    """Scales the ICP Hessian's translation part; < 1 admits that neighbouring residuals
    are correlated."""
    yaw_information_scale: float = Field(0.3, gt=0.0)
    """The same for its yaw part, larger because the matches' yaw is better than their
    along-street translation: with it their claimed yaw σ is close to the error found
    against the truth.  See docs/decisions/012-cauchy-icp-and-yaw-weighting.md."""
    min_sigma_m: float = Field(0.01, ge=0.0)
    """Sigma added to the ICP translation (scan-to-scan sampling error the Hessian misses)."""
    min_sigma_rad: float = Field(0.0001, ge=0.0)
    """Sigma added to the ICP yaw: below the gyro's share over a keyframe interval, so
    that the matches, not the gyro, hold the heading where they see it.  See
    docs/decisions/012-cauchy-icp-and-yaw-weighting.md."""
    out_of_plane_sigma: float = Field(1.0, gt=0.0)
    """Sigma (rad, m) given to the roll, pitch and height a planar scan cannot see."""
    huber_k: float = Field(1.345, gt=0.0)
    """Huber threshold of the robust scan-matching noise."""
    older_keyframes: int = Field(3, ge=0)
    """A keyframe's scan is also matched to the scans of up to this many keyframes before
    the previous one, while ICP accepts them and they lie within ``max_older_m``, each
    match started from the chain of consecutive matches in between (``laser_odometry.py``).
    Along a street few surfaces face the motion, and a chain of consecutive matches adds
    up their along-street errors; a match across the chain does not.  See
    docs/decisions/013-matches-to-older-keyframes.md."""
    max_older_m: float = Field(12.0, gt=0.0)
    """Older scans farther than this (by the chain of matches) are not matched: the error
    of one match grows with its baseline (docs/decisions/013-matches-to-older-keyframes.md)."""
    degenerate_ratio: float | None = Field(1e-2, gt=0.0, lt=1.0)
    """A match's in-plane direction whose information is below this fraction of its best
    direction's is degenerate (a tunnel's axis): it gets no information and ICP's motion
    along it is replaced by the prediction (Zhang, Kaess & Singh 2016).  None: keep every
    direction.  docs/decisions/26-degenerate-scan-matches.md."""
    degeneracy_probe_m: float = Field(0.2, gt=0.0)
    """A weak direction is degenerate only when the scans re-matched this far along it
    fit about as well (``scanmatch._Probe``): weak information from surfaces that face
    the motion is real, from walls parallel to it is normal-estimation noise."""
    degeneracy_lever_m: float = Field(10.0, gt=0.0)
    """Lever arm that puts yaw on the scale of translation for the degeneracy analysis
    (1 mrad of yaw counts as 1 cm at 10 m, the laser's typical range in a street)."""


class GroundSettings(_Section):
    """The ground seen by a vertical laser: a line fitted under the body, on a plane landmark.

    A 2D laser whose scan plane contains the vertical sees the ground as a line below
    the body.  Each keyframe's line is put on a plane landmark (``OrientedPlane3``)
    shared by the keyframes of ``plane_length_m`` of travel, so that the body's height
    above the ground and its tilt across the scan are measured against one surface
    instead of drifting with the IMU's vertical channel.  A new plane takes over after
    that distance (the keyframe at the switch observes both), so that slopes and
    crossfalls are followed rather than flattened.
    """

    laser: str | None = None
    """Which laser; ``None`` = the first laser other than the front end's with a ``T_BS``."""
    cone_deg: float = Field(70.0, gt=0.0, lt=90.0)
    """Only beams within this angle of straight down (by the predicted attitude) are
    ground candidates: the road beside and under a car, not the walls.  Wide, because a
    vertical laser mounted with its blind sector down (the simulated rig's) first sees
    the ground 45° off the nadir; at 0.9 m height 70° reaches 2.5 m to either side."""
    min_points: int = Field(20, ge=5)
    """A line needs this many inliers."""
    min_span_m: float = Field(0.5, gt=0.0)
    """...spread over at least this length, or its tilt is not measured."""
    inlier_sigmas: float = Field(3.0, gt=0.0)
    """Inliers lie within this many range sigmas of the robustly fitted line."""
    max_tilt_deg: float = Field(10.0, gt=0.0)
    """A line tilted more than this from the horizontal is not ground (a ramp, a wall)."""
    plane_length_m: float = Field(100.0, gt=0.0)
    """Travel over which one plane landmark serves: long enough that the slope along the
    road is held, short enough to follow real grades
    (docs/decisions/020-ground-planes-every-100m.md)."""
    slope_sigma_rad: float = Field(0.05, gt=0.0)
    """Prior sigma of a plane's normal around the vertical (5 % grades are common).  A
    tight prior would hold the tilt on flat sites but bend a road with a grade flat
    (docs/decisions/023-unobserved-tilt-and-heading.md)."""
    min_sigma_m: float = Field(0.005, gt=0.0)
    """Floor of the height sigma: the ground is not a mathematical plane over a plane's
    ``plane_length_m``."""
    min_sigma_rad: float = Field(0.002, gt=0.0)
    """Floor of the tilt sigma."""
    huber_k: float = Field(1.345, gt=0.0)
    """Huber threshold (in sigmas) of the robust ground noise."""


class FacadeSettings(_Section):
    """Facade lines for the roll (``facades.py``): how a facade is found in each laser."""

    min_lateral_m: float = Field(1.5, gt=0.0)
    """A facade is at least this far beside the vertical laser."""
    min_height_m: float = Field(0.8, ge=0.0)
    """...and its points this far above it: parked cars and people are lower."""
    max_height_m: float = Field(20.0, gt=0.0)
    """Points higher than this are not used (sparse, and eaves and balconies)."""
    band_m: float = Field(0.05, gt=0.0)
    """Width of the histogram bins of the offset that finds the facade."""
    inlier_sigmas: float = Field(3.0, gt=0.0)
    """Points within this many range sigmas (the larger of the two lasers') of a line are
    on it."""
    min_points: int = Field(30, ge=5)
    """A line needs this many inliers."""
    min_span_m: float = Field(3.0, gt=0.0)
    """...spread over at least this length: 3 m suits street facades; an indoor rig, whose
    walls above the vertical laser are shorter, should lower it
    (docs/decisions/021-facade-factors-for-the-roll.md)."""
    wall_radius_m: float = Field(4.0, gt=0.0)
    """The horizontal laser's points within this (seen from above) of the vertical cut."""
    max_plane_tilt_deg: float = Field(30.0, gt=0.0, lt=90.0)
    """The vertical laser's plane may lean this far from the vertical."""
    min_sigma_rad: float = Field(0.0005, gt=0.0)
    """Floor of a line's sigma: walls are not exactly vertical."""
    huber_k: float = Field(1.345, gt=0.0)
    """Huber threshold (in sigmas)."""


class SolverSettings(_Section):
    """Batch Levenberg–Marquardt and incremental iSAM2."""

    method: Literal["isam2", "batch", "both"] = "isam2"
    """``isam2``: incremental result written; ``batch``: LM over the whole graph written;
    ``both``: LM written, its difference from iSAM2 reported."""
    fixed_lag_s: float | None = Field(20.0, gt=0.0)
    """With ``method: isam2``, the incremental pass is GTSAM's IncrementalFixedLagSmoother
    (iSAM2 over the last this many seconds; older keyframes are marginalised, and once
    the session is over a Rauch–Tung–Striebel pass smooths them back from the final
    window, ``backward.py``): memory and time per keyframe stay bounded however long the
    session (docs/decisions/008-fixed-lag-20s-with-backward-pass.md).  ``null``: iSAM2
    over the whole session (memory and update time grow with it).  ``batch`` and ``both``
    always run full iSAM2, as the batch solve needs the whole graph anyway.  Must exceed
    ``max_track_views`` keyframes (a track's views become factors only when it ends)."""
    update_every: int = Field(2, ge=1)
    """Update the incremental solver every this many keyframes (in between, the front end
    predicts from the IMU alone): fewer, larger updates cost less."""
    relinearize_threshold: float = Field(0.01, gt=0.0)
    """iSAM2 relinearisation threshold."""
    relinearize_skip: int = Field(10, ge=1)
    """iSAM2 relinearises every this many updates."""
    factorization: Literal["QR", "CHOLESKY"] = "QR"
    """Linear factorisation of iSAM2 and LM.  QR is the default because GTSAM 4.3 declares
    these poorly conditioned graphs (bias information ~1e9 beside pose information ~1e4)
    "indeterminate" under CHOLESKY (docs/decisions/007-qr-factorisation.md)."""
    max_iterations: int = Field(100, ge=1)
    """Levenberg–Marquardt iterations."""
    final_updates: int = Field(3, ge=0)
    """Extra iSAM2 updates without new factors at the end (each one more relinearisation
    and Gauss–Newton step), so that the incremental answer converges."""
    covariances: bool = True
    """Compute the marginal covariance of every keyframe pose."""


class TrustSettings(_Section):
    """Checks of the solved trajectory without ground truth (``trust.py``, decision 21): a
    solution failing one is reported ``degraded`` with the reason, never as a plain ok."""

    max_scan_refused_share: float = Field(0.25, gt=0.0, le=1.0)
    """More scan matches refused than this share: the laser contradicts the estimate
    (healthy urban sessions refuse 1–2 %; T_CL off by 10°: 43 %; IMU axes swapped: 96 %)."""
    max_hybrid_refused_share: float = Field(0.25, gt=0.0, le=1.0)
    """More hybrid ranges refused against their landmark than this share (healthy: 0 %;
    T_CL off by 10°: 32 %)."""
    laser_residual_share: float = Field(0.05, gt=0.0)
    """Accepted matches may differ from the solved relative pose by this share of the step
    (median over the matches) ..."""
    laser_residual_floor_m: float = Field(0.02, gt=0.0)
    """... or by this much, whichever is larger."""
    window_s: float = Field(5.0, gt=0.0)
    """Windows over which the solution is compared with the IMU's own prediction."""
    imu_chi2_factor: float = Field(10.0, gt=0.0)
    """The windows' median χ² (9 dof) may reach this many times its 99 % bound: the
    declared IMU noise leaves out the bias walk within a window and vibration."""
    max_speed_m_s: float = Field(100.0, gt=0.0)
    """A solved speed above this is divergence: nothing usable (exit code 4)."""


class FuseConfig(_Section):
    """The fuse stage's section of the run config."""

    keyframe_interval_s: float = Field(0.5, gt=0.0)
    """Time between keyframes (snapped to camera or scan times when those are used)."""
    factors: FactorSwitches = FactorSwitches()
    """Factor types switched on or off."""
    imu: ImuSettings = ImuSettings()
    """IMU preintegration."""
    init: InitSettings = InitSettings()
    """Initialisation and priors."""
    gnss: GnssSettings = GnssSettings()
    """GNSS factors."""
    hybrid: HybridSettings = HybridSettings()
    """Hybrid and bearing factors."""
    frontend: FrontendSettings = FrontendSettings()
    """Image feature tracking."""
    scan_matching: ScanMatchSettings = ScanMatchSettings()
    """Laser scan matching."""
    ground: GroundSettings = GroundSettings()
    """Ground factors from a vertical laser."""
    facades: FacadeSettings = FacadeSettings()
    """Facade factors from both lasers."""
    solver: SolverSettings = SolverSettings()
    """Optimisation."""
    trust: TrustSettings = TrustSettings()
    """Whether the solution can be trusted (no ground truth needed)."""
    max_duration_s: float | None = Field(None, gt=0.0)
    """Fuse only this many seconds from the session start (None: all of it)."""
    dense_decimation: int = Field(1, ge=1)
    """``trajectory_fused_dense.tum`` and ``trajectory_imu_only.tum`` keep every n-th IMU sample."""

    @model_validator(mode="after")
    def _check(self) -> FuseConfig:
        lag = self.solver.fixed_lag_s
        views = max(self.frontend.max_track_views, self.scan_matching.older_keyframes + 2)
        span = views * self.keyframe_interval_s
        if lag is not None and lag <= span:
            raise ValueError(
                f"solver.fixed_lag_s ({lag:g} s) must exceed a feature track's span and the "
                "oldest scan match's (max(frontend.max_track_views, "
                f"scan_matching.older_keyframes + 2) x keyframe_interval_s = {span:g} s)"
            )
        return self

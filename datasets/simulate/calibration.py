"""Simulated calibration sessions: a stand shown to the camera + laser rig in many poses.

Frames of a calibration session: the body is the camera (``cam0`` ``T_BS`` =
identity) and the world is the camera frame at rest (W = C = B); the sensor
stays still and the stand is moved between views.  ``scan0`` ``T_BS`` is the
*nominal* ``T_C_L`` of the mounting drawing (``rig.nominal_T_C_L``), only a
starting guess; the true ``T_C_L`` (``rig.true_T_C_L``) is in
``groundtruth/calibration.yaml``.

Two levels of API, so that Monte Carlo studies do not re-render:

* ``render_session(config) -> CleanSession``: stand poses, truth, and for
  every view the clean (anti-aliased, unblurred, noise-free) image and the
  clean laser ranges;
* ``noisy_views(session, noise_seed, noise)`` re-applies camera blur, pixel
  noise and range noise with any seed, and ``calibration_writer.write_session
  (session, out, noise_seed, noise)`` writes the native dataset from them;
* ``calibration_writer.simulate_calibration(config, out)`` does both with the
  config's seed (``CalibrationSimConfig`` is in ``calibration_config``).
"""

from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass, replace
from typing import Any

import numpy as np
from hybridnav.datasets.geometry import invert_T, transform_points
from hybridnav.datasets.progress import Progress, no_progress
from hybridnav.datasets.sensors import CameraConfig, LaserConfig
from hybridnav.datasets.simulate import rig
from hybridnav.datasets.simulate.adaptive_render import finish_image
from hybridnav.datasets.simulate.calibration_config import (
    SCAN_PERIOD_NS,
    START_NS,
    CalibrationSimConfig,
    NoiseModel,
    check_stand_fits,
    session_sensors,
    view_gap_ns,
)
from hybridnav.datasets.simulate.clutter import Background, build_background
from hybridnav.datasets.simulate.laser_model import LaserModel
from hybridnav.datasets.simulate.stand_laser import (
    beams_per_surface,
    clean_ranges,
    model_ranges,
    noisy_ranges,
)
from hybridnav.datasets.simulate.stand_poses import PoseLimits, assign_kinds, sample_pose
from hybridnav.datasets.simulate.stand_scene import SceneModel, stand_surfaces_O
from hybridnav.datasets.simulate.stand_truth import ViewTruth, evaluate_view
from hybridnav.datasets.simulate.view_render import StandViewRenderer, ViewPatch
from hybridnav.datasets.stands import CheckerboardStand, RingStand

AnyStand = RingStand | CheckerboardStand
PLATE_NAMES = ("front_plate", "back_plate", "board")
MIN_PLATE_BEAMS = 8
"""A valid view is drawn with at least this many beam centres on each plate (the board)."""
_POSE_STREAM, _SCENE_STREAM, _NOISE_STREAM, _LASER_STREAM = 1, 2, 3, 4


@dataclass(frozen=True)
class CleanView:
    """One view before sensor noise."""

    t_ns: int
    kind: str
    """``valid`` or how the view was made invalid (``ring_out``, ``laser_above`` ...)."""
    T_C_O: np.ndarray
    truth: ViewTruth
    patch: ViewPatch
    """The clean image as a patch over the session's background (saves memory)."""
    ranges: np.ndarray
    """(num_beams,) float64 noise-free ranges, NaN = no return (the first scan's when every
    scan is cast anew)."""
    scan_ranges: np.ndarray | None = None
    """(scans_per_view, num_beams) noise-free ranges of each scan, when the laser model casts
    every scan anew (angle jitter, random echo choice); ``None``: every scan is ``ranges``."""

    def clean_scan(self, k: int) -> np.ndarray:
        """Noise-free ranges of the view's scan ``k``."""
        return self.ranges if self.scan_ranges is None else self.scan_ranges[k]

    def image(self) -> np.ndarray:
        """(H, W, 3) float32 BGR in [0, 1], anti-aliased, no blur or noise."""
        return self.patch.image()


@dataclass(frozen=True)
class CleanSession:
    """A rendered session: configs, truth and clean signals of every view."""

    config: CalibrationSimConfig
    camera: CameraConfig
    laser: LaserConfig
    T_C_L: np.ndarray
    background: Background
    views: tuple[CleanView, ...]

    def scan_times_ns(self, view: CleanView) -> list[int]:
        """Timestamps of the view's scans."""
        return [view.t_ns + k * SCAN_PERIOD_NS for k in range(self.config.scans_per_view)]


@dataclass(frozen=True)
class NoisyView:
    """One view as the sensors deliver it."""

    t_ns: int
    image: np.ndarray | None
    """(H, W, 3) uint8 BGR (``None`` when only scans were asked for)."""
    scans: tuple[np.ndarray, ...]
    """float32 ranges of each scan, NaN = no return."""


def scene_for(stand: AnyStand, background: Background, T_C_O: np.ndarray) -> SceneModel:
    """The view's scene: the background and the stand placed at ``T_C_O`` (W = C)."""
    stand_surfaces = [s.transformed(T_C_O) for s in stand_surfaces_O(stand)]
    return SceneModel([*background.surfaces, *stand_surfaces], background.tiles)


def _draw_view(
    kind: str,
    config: CalibrationSimConfig,
    camera: CameraConfig,
    laser: LaserConfig,
    T_C_L: np.ndarray,
    background: Background,
    rng: np.random.Generator,
    limits: PoseLimits,
) -> tuple[np.ndarray, SceneModel, ViewTruth]:
    """A pose of ``kind`` whose line-of-sight verdict in the full scene agrees with it."""
    found: dict[str, Any] = {}

    def accept(T_C_O: np.ndarray) -> bool:
        model = scene_for(config.stand, background, T_C_O)
        truth = evaluate_view(config.stand, camera, laser, T_C_O, T_C_L, model)
        if truth.valid != (kind == "valid"):
            return False
        if kind == "valid":
            if truth.gap and not config.plate_gaps:
                return False
            hits = beams_per_surface(model, laser, T_C_L)
            plates = [k for k, s in enumerate(model.surfaces) if s.name in PLATE_NAMES]
            if min(hits[plates]) < MIN_PLATE_BEAMS:
                return False
        found.update(model=model, truth=truth)
        return True

    T_C_O = sample_pose(kind, config.stand, camera, laser, T_C_L, rng, limits, accept)
    return T_C_O, found["model"], found["truth"]


def render_session(
    config: CalibrationSimConfig, progress: Callable[[int, str], Progress] = no_progress
) -> CleanSession:
    """Draw the poses and render every view's clean image and laser ranges.

    Raises:
        ConfigError: the stand does not fit the camera, or no pose of a kind is found.
    """
    camera, laser = session_sensors(config)
    check_stand_fits(config.stand, camera, config)
    T_C_L = rig.true_T_C_L()
    pose_rng = np.random.default_rng([config.seed, _POSE_STREAM])
    background = build_background(np.random.default_rng([config.seed, _SCENE_STREAM]))
    limits = PoseLimits(min_distance=config.min_distance, max_distance=config.max_distance)
    kinds = assign_kinds(config.views, config.invalid_fraction, config.stand, pose_rng)
    gap = view_gap_ns(config.scans_per_view)
    renderer = StandViewRenderer(background, camera, config.supersample)
    bar: Progress = progress(config.views, "rendering calibration views")
    laser_rng = np.random.default_rng([config.seed, _LASER_STREAM])
    views = []
    for i, kind in enumerate(kinds):
        T_C_O, model, truth = _draw_view(
            kind, config, camera, laser, T_C_L, background, pose_rng, limits
        )
        patch = renderer.render(model.surfaces[len(background.surfaces) :], model)
        ranges, per_scan = laser_scans(config, model, laser, T_C_L, laser_rng)
        views.append(CleanView(START_NS + i * gap, kind, T_C_O, truth, patch, ranges, per_scan))
        bar.advance()
    bar.close()
    return CleanSession(config, camera, laser, T_C_L, background, tuple(views))


def laser_scans(
    config: CalibrationSimConfig,
    model: SceneModel,
    laser: LaserConfig,
    T_C_L: np.ndarray,
    rng: np.random.Generator,
) -> tuple[np.ndarray, np.ndarray | None]:
    """Clean ranges of one view by the config's laser model: (ranges, per-scan ranges or None)."""
    if config.laser.is_default:
        return clean_ranges(
            model, laser, T_C_L, rig.LASER_DIVERGENCE_RAD, config.beam_subrays
        ), None
    n_cast = config.scans_per_view if config.laser.per_scan else 1
    casts = [
        model_ranges(model, laser, T_C_L, config.beam_subrays, config.laser, rng)
        for _ in range(n_cast)
    ]
    return casts[0], (np.stack(casts) if config.laser.per_scan else None)


def recast_laser(
    session: CleanSession, laser_model: LaserModel, beam_subrays: int | None = None
) -> CleanSession:
    """The same session (poses, images, truth) seen by another laser model.

    Poses do not depend on the laser model (they are drawn with thin centre rays), so a
    session rendered with any model and re-cast equals one rendered with the new model.
    """
    update: dict[str, Any] = {"laser": laser_model}
    if beam_subrays is not None:
        update["beam_subrays"] = beam_subrays
    config = session.config.model_copy(update=update)
    rng = np.random.default_rng([config.seed, _LASER_STREAM])
    views = []
    for view in session.views:
        model = scene_for(config.stand, session.background, view.T_C_O)
        ranges, per_scan = laser_scans(config, model, session.laser, session.T_C_L, rng)
        views.append(replace(view, ranges=ranges, scan_ranges=per_scan))
    return replace(session, config=config, views=tuple(views))


def noisy_views(
    session: CleanSession,
    noise_seed: int | None = None,
    noise: NoiseModel | None = None,
    images: bool = True,
) -> Iterator[NoisyView]:
    """The session's views with sensor noise drawn from ``noise_seed`` (default: the seed).

    Image and range noise come from separate streams of the seed, so the scans are the
    same whether or not images are made; ``images=False`` (laser-only Monte Carlo, as the
    paper's 100 simulations of every laser point) skips the 0.1 s per image.
    """
    noise = noise or session.config.noise
    seed = session.config.seed if noise_seed is None else noise_seed
    image_rng = np.random.default_rng([seed, _NOISE_STREAM, 0])
    scan_rng = np.random.default_rng([seed, _NOISE_STREAM, 1])
    for view in session.views:
        image = (
            finish_image(view.image(), image_rng, noise.blur_sigma, noise.pixel_noise)
            if images
            else None
        )
        growth = session.config.laser.range_noise_per_m
        scans = tuple(
            noisy_ranges(view.clean_scan(k), session.laser, noise.range_sigma, scan_rng, growth)
            for k in range(session.config.scans_per_view)
        )
        yield NoisyView(view.t_ns, image, scans)


def feature_rows(session: CleanSession) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """True p2, p3, p4 of every view in L (N, 3, 2) and O (N, 3, 2), and p23, p34, pB3 (N, 3).

    NaN where a view lacks a point (or has no ring stand); p34 is the 3-D distance
    between the laser points p3 and p4 (p4 at x = d on ``morozov2024``).
    """
    n = len(session.views)
    p_L = np.full((n, 3, 2), np.nan)
    p_O = np.full((n, 3, 2), np.nan)
    dist = np.full((n, 3), np.nan)
    stand = session.config.stand
    if isinstance(stand, CheckerboardStand):
        return p_L, p_O, dist
    B = np.array([0.0, *stand.corner_yz("B")])
    for i, view in enumerate(session.views):
        T_L_O = invert_T(session.T_C_L) @ view.T_C_O
        pts = [view.truth.cuts[k] for k in ("p2", "p3", "p4")]
        for j, cut in enumerate(pts):
            if cut is not None:
                p_O[i, j] = cut.p_O[1:]
                p_L[i, j] = transform_points(T_L_O, cut.p_O)[:2]
        if pts[0] is not None and pts[1] is not None:
            dist[i, 0] = np.linalg.norm(pts[0].p_O - pts[1].p_O)
        if pts[1] is not None and pts[2] is not None:
            dist[i, 1] = np.linalg.norm(pts[1].p_O - pts[2].p_O)
        if pts[1] is not None:
            dist[i, 2] = np.linalg.norm(pts[1].p_O - B)
    return p_L, p_O, dist

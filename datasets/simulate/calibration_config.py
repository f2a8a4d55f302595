"""Configuration of a simulated calibration session, kept light to import.

The command line validates its options against these models before any
rendering module (open3d) is imported, so that a bad option fails fast with
one line.  Frames and conventions are described in ``calibration.py``.
"""

from __future__ import annotations

import math
from typing import Annotated

import numpy as np
from hybridnav.datasets.errors import ConfigError
from hybridnav.datasets.sensors import CameraConfig, LaserConfig
from hybridnav.datasets.simulate import rig
from hybridnav.datasets.simulate.laser_model import LaserModel
from hybridnav.datasets.stands import CheckerboardStand, Morozov2024Stand, RingStand, Stand
from pydantic import BaseModel, ConfigDict, Field

START_NS = 1_700_000_000_000_000_000
"""Time of the first view (an arbitrary epoch, 2023-11-14)."""
SCAN_PERIOD_NS = 25_000_000
"""Scans of a view are 25 ms apart (a 40 Hz scanner)."""
NonNegative = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]


class NoiseModel(BaseModel):
    """What the sensors add to the clean signals; re-applicable with any seed."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    pixel_noise: NonNegative = 2.0
    """Standard deviation of the Gaussian pixel noise (grey levels of 255)."""
    blur_sigma: NonNegative = 0.6
    """Gaussian blur of the optics (pixels); 0 for none."""
    range_sigma: NonNegative = 0.01
    """Standard deviation of the laser range noise (m)."""


class CalibrationSimConfig(BaseModel):
    """Everything a simulated calibration session is made from (the CLI options)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    stand: Stand = Field(default_factory=Morozov2024Stand)
    """The stand (SPEC section 3), written to ``dataset.yaml``."""
    views: int = Field(20, ge=1)
    """Camera frames; the stand is still during each."""
    scans_per_view: int = Field(10, ge=1, le=1000)
    """Scans per view, at t_image + k·25 ms."""
    seed: int = Field(0, ge=0)
    """Seeds poses, background and noise: same seed, byte-identical dataset."""
    invalid_fraction: float = Field(0.2, ge=0.0, le=1.0)
    """Fraction of views that break the paper's valid-view rule on purpose."""
    distortion: bool = False
    """Render through the rig's radtan lens distortion."""
    plate_gaps: bool = True
    """Allow valid views where the laser sees the background between the plates just past p3
    (oblique views, where the overlap ``m`` no longer hides the diagonal); off keeps only
    views in which the plates overlap for the laser, as the stand is designed to."""
    noise: NoiseModel = NoiseModel()
    supersample: int = Field(4, ge=1, le=8)
    """Sub-samples per axis in edge pixels (anti-aliasing)."""
    beam_subrays: int = Field(9, ge=1, le=64)
    """Rays across each laser beam's footprint (1: thin beams, no mixed returns)."""
    laser: LaserModel = LaserModel()
    """Footprint width, edge response (mean, echoes), angle jitter, range bias and noise
    growth of the laser (``laser_model.py``); the default is the original laser."""
    min_distance: float = Field(1.2, gt=0.0)
    """Nearest stand distance from the camera (m)."""
    max_distance: float = Field(3.0, gt=0.0)
    """Farthest stand distance from the camera (m)."""


def view_gap_ns(scans_per_view: int) -> int:
    """Time between views: at least 1 s, and twice the span of a view's scans, in 0.5 s steps,
    so that every scan is nearer its own image than half the gap between images."""
    span = 2 * scans_per_view * SCAN_PERIOD_NS
    half_second = 500_000_000
    return max(1_000_000_000, math.ceil(span / half_second) * half_second)


def session_sensors(config: CalibrationSimConfig) -> tuple[CameraConfig, LaserConfig]:
    """cam0 (body = camera) and scan0 (nominal mounting) configs of a session."""
    rate = 1e9 / view_gap_ns(config.scans_per_view)
    camera = rig.camera_config(rate_hz=rate, distortion=config.distortion)
    camera = CameraConfig(**{**camera.model_dump(), "T_BS": np.eye(4)})
    laser = rig.laser_config(range_sigma=config.noise.range_sigma, T_BS=rig.nominal_T_C_L())
    return camera, laser


def check_stand_fits(
    stand: RingStand | CheckerboardStand,
    camera: CameraConfig,
    config: CalibrationSimConfig,
    source: str = "--stand",
) -> None:
    """Refuse a stand that cannot be imaged whole and sharp at the allowed distances.

    Raises:
        ConfigError: the rings (corner grid) do not fit in the image facing the camera
            at the farthest distance, or the rings are too small at the nearest.
    """
    if isinstance(stand, CheckerboardStand):
        cols, rows = stand.inner_corners
        half = np.array([(cols - 1) / 2.0, (rows - 1) / 2.0]) * stand.square
        what = "corner grid"
    else:
        half = np.full(2, stand.b / 2.0 + stand.c + stand.r_out)
        what = "rings"
        if stand.r_in * camera.intrinsics[0] / config.min_distance < 2.0:
            raise ConfigError(
                source, f"rings too small to image: r_in = {stand.r_in} m is under 2 px at 1.2 m"
            )
    margin = 10.0
    w, h = camera.resolution
    fx, fy = camera.intrinsics[:2]
    avail = np.array([(w / 2.0 - margin) / fx, (h / 2.0 - margin) / fy]) * config.max_distance
    if np.any(half > avail):
        raise ConfigError(
            source,
            f"stand too big for the camera: its {what} span {2 * half[0]:.2f} m x "
            f"{2 * half[1]:.2f} m but the {w}x{h} image covers {2 * avail[0]:.2f} m x "
            f"{2 * avail[1]:.2f} m at the farthest allowed distance {config.max_distance} m",
        )

"""Options of a simulated navigation session, validated once for the CLI and for callers.

A bad value becomes one ``ConfigError`` naming the command-line option, so
that ``hybridnav simulate navigation`` and library callers see the same
message.
"""

from __future__ import annotations

from typing import Any, Literal

from hybridnav.datasets.errors import ConfigError
from hybridnav.datasets.simulate import rig
from pydantic import BaseModel, ConfigDict, Field, ValidationError

MAX_DURATION_S = 24 * 3600.0

SCENES = ("urban", "corridor", "tunnel", "curved_tunnel", "hallway")
LANE_SCENES = ("tunnel", "curved_tunnel", "hallway")
"""Scenes of one long lane where a horizontal laser sees no motion along it
(``lane_layouts.py``)."""
UNDERGROUND = ("corridor", *LANE_SCENES)
LANE_FIELDS = frozenset({"lane_features", "feature_spacing_m"})
"""Options of the lane scenes only (recorded in ``dataset.yaml`` for those scenes)."""


class NavigationSimConfig(BaseModel):
    """Everything that determines a simulated navigation session (same config -> same bytes)."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    scene: Literal["urban", "corridor", "tunnel", "curved_tunnel", "hallway"] = "urban"
    """``urban`` streets (GNSS possible), the ``corridor`` underground car park, a straight
    or gently meandering road ``tunnel`` / ``curved_tunnel`` (10 × 6 m, smooth walls), or a
    long indoor ``hallway`` (3 m wide): in the last three a horizontal laser sees nothing
    that moves along the lane (docs/fusion-degeneracy.md).  No GNSS but in ``urban``."""
    lane_features: Literal["none", "lamps", "niches"] = "none"
    """Lane scenes only: every ``feature_spacing_m``, lamps above the laser's plane (seen
    by the camera only) or niches down to the floor (seen by the laser too)."""
    feature_spacing_m: float = Field(50.0, ge=2.0, le=1000.0)
    """Lane scenes only: distance between lamps or niches, metres."""
    duration_s: float = Field(60.0, gt=0.0, le=MAX_DURATION_S)
    """Simulated time, seconds."""
    seed: int = Field(0, ge=0)
    """Seed of every random choice: layout, route, noise."""
    imu_grade: Literal["adis16448", "tactical", "consumer"] = "adis16448"
    """Noise densities of ``rig.IMU_GRADES``; EuRoC's ADIS16448 by default."""
    imu_rate_hz: float = Field(200.0, gt=0.0, le=2000.0)
    camera_rate_hz: float = Field(10.0, ge=0.0, le=60.0)
    """Camera frame rate; 0 = no camera."""
    laser_rate_hz: float = Field(40.0, gt=0.0, le=100.0)
    image_scale: float = Field(0.625, gt=0.0, le=1.0)
    """Scale of the rig camera's 1024×768 resolution and focal length.  The default 0.625
    (640×480, VGA like most navigation cameras) keeps a session faster than real time on
    two cores; 1 renders the full 1024×768 at about 1.7× real time."""
    supersample: int = Field(1, ge=1, le=4)
    """Rays per pixel along each axis (anti-aliasing; textures are mip-mapped anyway)."""
    camera_distortion: bool = False
    """Render with the rig's mild radtan distortion (and declare it in cam0/sensor.yaml)."""
    range_sigma: float = Field(0.01, ge=0.0, le=1.0)
    """Laser range noise, one sigma, metres."""
    beam_sub_rays: int = Field(3, ge=1, le=15)
    """Rays across each beam's footprint (mixed returns at edges); 1 = thin ideal beams."""
    vertical_laser: bool = False
    """Add ``scan1``, a second scanner on the roof sweeping the vertical plane across the car."""
    gnss: bool = False
    """Write ``gnss0`` fixes with outages (GNSS-denied is the standard case)."""
    gnss_sigma_m: float = Field(1.0, gt=0.0, le=100.0)
    start: Literal["rest", "moving"] = "rest"
    """``rest``: the car stands still for the first 2 s (``route.START_STILL_S``);
    ``moving``: no standing phase, speed and sway present at the first sample (decision 21)."""
    start_offset_s: float = Field(0.0, ge=0.0, le=MAX_DURATION_S)
    """Write the session from this time of a longer drive on (a mid-drive segment, which may
    begin in a turn or while braking); 0 = from the drive's start (decision 21)."""
    noise_free: bool = False
    """Perfect sensors: no IMU noise or bias, no range noise, thin beams, no pixel noise."""
    name: str | None = Field(None, min_length=1)
    """Dataset name in ``dataset.yaml``; default: the output folder's name."""


OPTION_NAMES = {
    "scene": "--scene",
    "lane_features": "--lane-features",
    "feature_spacing_m": "--feature-spacing",
    "duration_s": "--duration",
    "seed": "--seed",
    "imu_grade": "--imu-grade",
    "imu_rate_hz": "--imu-rate",
    "camera_rate_hz": "--camera-rate",
    "laser_rate_hz": "--laser-rate",
    "image_scale": "--image-scale",
    "supersample": "--supersample",
    "camera_distortion": "--camera-distortion",
    "range_sigma": "--range-sigma",
    "beam_sub_rays": "--beam-sub-rays",
    "vertical_laser": "--vertical-laser",
    "gnss": "--gnss",
    "gnss_sigma_m": "--gnss-sigma",
    "start": "--start",
    "start_offset_s": "--start-offset",
    "noise_free": "--noise-free",
    "name": "--name",
}
"""Config field -> the command-line option that sets it (for error messages)."""


def navigation_config(**options: Any) -> NavigationSimConfig:
    """Validate options; raise one ``ConfigError`` naming the offending option."""
    try:
        config = NavigationSimConfig(**options)
    except ValidationError as exc:
        err = exc.errors()[0]
        field = str(err["loc"][0]) if err["loc"] else "options"
        option = OPTION_NAMES.get(field, field)
        value = err.get("input")
        if field == "scene":
            problem = f"unknown scene {value!r} (choose {', '.join(SCENES)})"
        elif field == "start":
            problem = f"unknown start {value!r} (choose rest or moving)"
        elif field == "lane_features":
            problem = f"unknown lane features {value!r} (choose none, lamps or niches)"
        elif field == "imu_grade":
            problem = f"unknown IMU grade {value!r} (choose {', '.join(rig.IMU_GRADES)})"
        else:
            problem = f"{err['msg'].lower()} (got {value!r})"
        raise ConfigError(option, problem) from exc
    if config.gnss and config.scene in UNDERGROUND:
        raise ConfigError(
            "--gnss", f"the {config.scene} scene is underground, where no satellite fix exists"
        )
    if config.scene not in LANE_SCENES:
        for key in sorted(LANE_FIELDS):
            if getattr(config, key) != NavigationSimConfig.model_fields[key].default:
                raise ConfigError(
                    OPTION_NAMES[key], f"only for the lane scenes ({', '.join(LANE_SCENES)})"
                )
    return config

"""``hybridnav simulate ...``: write simulated datasets with ground truth (SPEC section 4).

One sub-app, one function per command; heavy imports live inside the
command functions so that ``hybridnav --help`` stays instant.  Options are
validated by the library (``ConfigError``, one line, non-zero exit), not by
typer, so that a bad value gets the same one-line message everywhere.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console

simulate_app = typer.Typer(
    help="Generate simulated sessions (native layout, ground truth included).",
    no_args_is_help=True,
)

_stderr = Console(stderr=True, highlight=False, soft_wrap=True)


def register(app: typer.Typer) -> None:
    """Add the ``simulate`` sub-app to ``app``."""
    app.add_typer(simulate_app, name="simulate")


_FORCE_HELP = "Replace OUT even when it is not a dataset hybridnav simulated (it is deleted)."


def check_target(out: Path, force: bool) -> Path:
    """The folder to simulate into, refused when replacing it could lose a user's files.

    ``simulate`` replaces OUT atomically; that is only safe when OUT is absent,
    an empty folder, or a dataset written by ``hybridnav simulate`` (its
    ``dataset.yaml`` notes say so).  Anything else (a file, a folder of the
    user's data, a recording) needs ``--force``.  ``.`` and other names
    without a final component are refused: the dataset's folder would be the
    current one.

    Raises:
        ConfigError: naming OUT and why it is kept.
    """
    from hybridnav.datasets.errors import ConfigError, InputError
    from hybridnav.datasets.layout import DATASET_YAML
    from hybridnav.datasets.yamlio import load_yaml

    resolved = out.resolve()
    if out.name in ("", ".", "..") or resolved == resolved.parent:
        raise ConfigError(out, "give a new folder name for the dataset (not '.', '..' or '/')")
    check_name(out.name, "OUT")
    if force or not (out.exists() or out.is_symlink()):
        return out
    if not out.is_dir() or out.is_symlink():
        raise ConfigError(out, "exists and is not a folder; --force replaces it")
    if not any(out.iterdir()):
        return out
    try:
        info = load_yaml(out / DATASET_YAML)
    except InputError:
        info = None
    notes = info.get("notes") if isinstance(info, dict) else None
    simulator = notes.get("simulator") if isinstance(notes, dict) else None
    if not (isinstance(simulator, str) and simulator.startswith("hybridnav simulate")):
        raise ConfigError(
            out, "is a non-empty folder that hybridnav did not simulate; --force replaces it"
        )
    return out


def check_name(name: str, option: str) -> None:
    """Refuse a dataset name that could not be ``OUT/<name>/`` of a run or printed safely.

    Raises:
        ConfigError: naming the option.
    """
    from hybridnav.datasets.errors import ConfigError
    from hybridnav.datasets.limits import name_problem, printable

    problem = name_problem(name)
    if problem is not None:
        raise ConfigError(option, f"dataset name '{printable(name, 40)}' {problem}")


class _Bar:
    """A rich progress bar behind the ``datasets.progress.Progress`` interface."""

    def __init__(self, progress, total: int, description: str) -> None:
        self._progress = progress
        self._task = progress.add_task(description, total=total)

    def advance(self, steps: int = 1) -> None:
        self._progress.advance(self._task, steps)

    def close(self) -> None:
        self._progress.update(self._task, visible=False)


@simulate_app.command("calibration")
def calibration_command(
    out: Annotated[Path, typer.Argument(help="Dataset folder to write (replaced atomically).")],
    stand: Annotated[
        str | None,
        typer.Option(help="Stand type: morozov2024 (default), hoang2014 or checkerboard."),
    ] = None,
    views: Annotated[int, typer.Option(help="Camera frames (stand still during each).")] = 20,
    scans_per_view: Annotated[int, typer.Option(help="Laser scans per view, 25 ms apart.")] = 10,
    seed: Annotated[int, typer.Option(help="Seed: same seed, byte-identical dataset.")] = 0,
    range_sigma: Annotated[float, typer.Option(help="Laser range noise sigma (m).")] = 0.01,
    invalid_fraction: Annotated[
        float, typer.Option(help="Fraction of views that break the valid-view rule.")
    ] = 0.2,
    distortion: Annotated[
        bool, typer.Option("--distortion/--no-distortion", help="Radtan lens distortion.")
    ] = False,
    plate_gaps: Annotated[
        bool,
        typer.Option(
            "--plate-gaps/--no-plate-gaps",
            help="Allow valid views where the laser sees between the plates past p3.",
        ),
    ] = True,
    pixel_noise: Annotated[float, typer.Option(help="Pixel noise sigma (grey levels).")] = 2.0,
    blur: Annotated[float, typer.Option(help="Optics blur sigma (pixels).")] = 0.6,
    supersample: Annotated[
        int, typer.Option(help="Anti-aliasing sub-samples per axis in edge pixels.")
    ] = 4,
    stand_file: Annotated[
        Path | None,
        typer.Option(help="YAML of stand parameters overriding the defaults (b, d, m, ...)."),
    ] = None,
    force: Annotated[bool, typer.Option("--force", help=_FORCE_HELP)] = False,
    beam_subrays: Annotated[
        int, typer.Option(help="Rays across each laser beam's footprint (1: thin beams).")
    ] = 9,
    beam_divergence: Annotated[
        float, typer.Option(help="Laser footprint width in angle increments (1 = 0.25°).")
    ] = 1.0,
    edge_response: Annotated[
        str,
        typer.Option(
            help="What a beam straddling an edge reports: mean, first, last, strongest, mixed."
        ),
    ] = "mean",
    mixed_probability: Annotated[
        float, typer.Option(help="With --edge-response mixed: chance of a mixed return.")
    ] = 0.5,
    angle_jitter: Annotated[
        float, typer.Option(help="Beam-angle jitter per scan, up to this many increments (≤ 0.5).")
    ] = 0.0,
    reflectance_bias: Annotated[
        float, typer.Option(help="Range bias (m) on a black surface, × (1 − reflectance).")
    ] = 0.0,
    incidence_bias: Annotated[
        float, typer.Option(help="Range bias (m) at grazing incidence, × (1 − |cos|).")
    ] = 0.0,
    range_noise_growth: Annotated[
        float, typer.Option(help="Range noise added per metre of range (σ = σ_r + k·r).")
    ] = 0.0,
) -> None:
    """Simulate a calibration session: the stand in random poses before the camera + laser."""
    from hybridnav.datasets.simulate.calibration_options import (
        config_from_options,
        stand_from_options,
    )
    from hybridnav.datasets.simulate.calibration_writer import simulate_calibration
    from rich.progress import Progress

    stand_model = stand_from_options(stand, stand_file)
    config = config_from_options(
        stand_model,
        stand_source=str(stand_file) if stand_file is not None else "--stand",
        views=views,
        scans_per_view=scans_per_view,
        seed=seed,
        range_sigma=range_sigma,
        invalid_fraction=invalid_fraction,
        distortion=distortion,
        plate_gaps=plate_gaps,
        pixel_noise=pixel_noise,
        blur_sigma=blur,
        supersample=supersample,
        beam_subrays=beam_subrays,
        divergence_increments=beam_divergence,
        edge_response=edge_response,
        mixed_probability=mixed_probability,
        angle_jitter=angle_jitter,
        reflectance_bias_m=reflectance_bias,
        incidence_bias_m=incidence_bias,
        range_noise_per_m=range_noise_growth,
    )
    check_target(out, force)  # after the options: a typo is named before the folder
    with Progress(console=_stderr, transient=True) as progress:
        path = simulate_calibration(config, out, lambda n, d: _Bar(progress, n, d))
    n_invalid = round(config.invalid_fraction * config.views)
    typer.echo(
        f"wrote {path}: {config.stand.type} stand, {config.views} views "
        f"({n_invalid} invalid on purpose), {config.scans_per_view} scans per view"
    )


@simulate_app.command("navigation")
def navigation_command(
    out: Annotated[Path, typer.Argument(help="Dataset folder to write (replaced atomically).")],
    scene: Annotated[
        str,
        typer.Option(
            help="urban (streets), corridor (car park), tunnel, curved_tunnel or hallway."
        ),
    ] = "urban",
    lane_features: Annotated[
        str, typer.Option(help="Lane scenes: none, lamps or niches along the walls.")
    ] = "none",
    feature_spacing: Annotated[
        float, typer.Option(help="Lane scenes: metres between lamps or niches.")
    ] = 50.0,
    duration: Annotated[float, typer.Option(help="Simulated seconds.")] = 60.0,
    seed: Annotated[int, typer.Option(help="Seed: same seed, byte-identical dataset.")] = 0,
    imu_grade: Annotated[
        str, typer.Option(help="IMU noise: adis16448 (EuRoC's), tactical or consumer.")
    ] = "adis16448",
    imu_rate: Annotated[float, typer.Option(help="IMU rate (Hz).")] = 200.0,
    camera_rate: Annotated[float, typer.Option(help="Camera rate (Hz); 0 = no camera.")] = 10.0,
    laser_rate: Annotated[float, typer.Option(help="Laser scan rate (Hz).")] = 40.0,
    image_scale: Annotated[
        float,
        typer.Option(help="Scale of the 1024x768 camera (0.625 -> 640x480; 1 is 1.7x slower)."),
    ] = 0.625,
    supersample: Annotated[int, typer.Option(help="Rays per pixel along each axis.")] = 1,
    camera_distortion: Annotated[
        bool, typer.Option("--camera-distortion/--no-camera-distortion", help="Radtan lens.")
    ] = False,
    range_sigma: Annotated[float, typer.Option(help="Laser range noise sigma (m).")] = 0.01,
    beam_sub_rays: Annotated[
        int, typer.Option(help="Rays across a beam's footprint (mixed returns at edges).")
    ] = 3,
    vertical_laser: Annotated[
        bool, typer.Option("--vertical-laser", help="Add scan1, a vertical roof scanner.")
    ] = False,
    gnss: Annotated[bool, typer.Option("--gnss", help="Write gnss0 fixes with outages.")] = False,
    gnss_sigma: Annotated[float, typer.Option(help="GNSS noise sigma per axis (m).")] = 1.0,
    noise_free: Annotated[
        bool, typer.Option("--noise-free", help="Perfect sensors (no noise, no IMU bias).")
    ] = False,
    start: Annotated[
        str, typer.Option(help="rest (2 s standing first) or moving (in motion at t = 0).")
    ] = "rest",
    start_offset: Annotated[
        float, typer.Option(help="Begin the session this many seconds into a longer drive.")
    ] = 0.0,
    name: Annotated[
        str | None, typer.Option(help="Dataset name (default: the folder's name).")
    ] = None,
    force: Annotated[bool, typer.Option("--force", help=_FORCE_HELP)] = False,
) -> None:
    """Simulate a navigation session: IMU, camera and laser(s) driven through a scene."""
    from hybridnav.datasets.simulate.navigation_options import navigation_config

    config = navigation_config(
        scene=scene,
        lane_features=lane_features,
        feature_spacing_m=feature_spacing,
        duration_s=duration,
        seed=seed,
        imu_grade=imu_grade,
        imu_rate_hz=imu_rate,
        camera_rate_hz=camera_rate,
        laser_rate_hz=laser_rate,
        image_scale=image_scale,
        supersample=supersample,
        camera_distortion=camera_distortion,
        range_sigma=range_sigma,
        beam_sub_rays=beam_sub_rays,
        vertical_laser=vertical_laser,
        gnss=gnss,
        gnss_sigma_m=gnss_sigma,
        noise_free=noise_free,
        start=start,
        start_offset_s=start_offset,
        name=name,
    )
    from hybridnav.datasets.simulate.navigation import simulate_navigation
    from rich.progress import Progress

    check_target(out, force)  # after the options: a typo is named before the folder
    if name is not None:
        check_name(name, "--name")

    with Progress(console=_stderr, transient=True) as progress:
        path = simulate_navigation(config, out, lambda n, d: _Bar(progress, n, d))
    sensors = ["imu0", "scan0"] + (["scan1"] if vertical_laser else [])
    sensors += (["cam0"] if camera_rate > 0 else []) + (["gnss0"] if gnss else [])
    typer.echo(f"wrote {path}: {duration:g} s {scene} drive, seed {seed}, {', '.join(sensors)}")

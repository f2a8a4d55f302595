"""``hybridnav demo [OUT]``: the whole pipeline on a built-in simulated default.

Simulates a small calibration session and a 60-second navigation session with
the simulator's library API, runs every stage through the runner (calibration
first, then navigation with ``--calibration`` = the calibration just made),
prints a table of key figures read from the two ``metrics.json`` files and the
paths of the reports and recordings.  A second call reuses the simulated
datasets and every cached stage output.
"""

from __future__ import annotations

import csv
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from rich.table import Table

CALIBRATION_NAME = "demo-calibration"
NAVIGATION_NAME = "demo-navigation"
DATASETS = "datasets"
DEMO_CONFIG = "demo-config.yaml"
CALIBRATION_SIM: dict[str, Any] = {"views": 14, "scans_per_view": 5, "seed": 1}
"""A small stand session: 14 views (3 invalid on purpose), 5 scans each."""
NAVIGATION_SIM: dict[str, Any] = {
    "duration_s": 60.0,
    "seed": 1,
    "image_scale": 0.5,
    "vertical_laser": True,
}
"""A minute of urban driving with both lasers; a half-size camera keeps rendering quick."""
RUN_CONFIG = """\
# The demo's run config (hybridnav run --config): defaults except what keeps it quick.
map:
  color_frame_stride: 2
report:
  rerun_image_hz: 2.0
"""


def register(app: typer.Typer) -> None:
    """Add ``demo`` to ``app``."""
    app.command("demo")(demo)


class _Bar:
    """A rich progress task behind the ``datasets.progress.Progress`` interface."""

    def __init__(self, progress: Any, total: int, description: str) -> None:
        self._progress = progress
        self._task = progress.add_task(description, total=total or None)

    def advance(self, steps: int = 1) -> None:
        self._progress.advance(self._task, steps)

    def close(self) -> None:
        self._progress.update(self._task, visible=False)


def simulate(data: Path, stderr: Console) -> tuple[Path, Path]:
    """Write the two demo datasets under ``data`` unless they are there already."""
    from hybridnav.datasets.simulate.calibration_options import (
        config_from_options,
        stand_from_options,
    )
    from hybridnav.datasets.simulate.calibration_writer import simulate_calibration
    from hybridnav.datasets.simulate.navigation import simulate_navigation
    from hybridnav.datasets.simulate.navigation_options import navigation_config
    from rich.progress import Progress

    calibration, navigation = data / CALIBRATION_NAME, data / NAVIGATION_NAME
    with Progress(console=stderr, transient=True) as progress:
        bars = lambda n, d: _Bar(progress, n, d)  # noqa: E731
        if not (calibration / "dataset.yaml").is_file():
            config = config_from_options(stand_from_options(None, None), **CALIBRATION_SIM)
            simulate_calibration(config, calibration, bars)
        if not (navigation / "dataset.yaml").is_file():
            simulate_navigation(navigation_config(**NAVIGATION_SIM), navigation, bars)
    return calibration, navigation


def _get(data: dict[str, Any] | None, *keys: str | int) -> Any:
    for key in keys:
        if data is None:
            return None
        data = data[key] if isinstance(key, int) else data.get(key)
    return data


def stage_wall_s(folder: Path) -> float:
    """Total wall time of the stages ``cost.csv`` lists (the report's own is not known)."""
    path = folder / "cost.csv"
    if not path.is_file():
        return 0.0
    with open(path, newline="", encoding="utf-8") as fh:
        return sum(float(row["wall_s"]) for row in csv.DictReader(fh))


def key_figures(
    calibration: dict[str, Any], navigation: dict[str, Any], stage_wall_s: float | None
) -> list[tuple[str, Any, str]]:
    """(label, value from metrics.json, unit) of the demo's summary table; the stages' wall
    time comes from their ``cost.csv`` (timings are kept out of metrics.json)."""
    chosen = _get(calibration, "calibration", "methods", 0)
    fused = _get(navigation, "trajectory", "fused")
    imu = _get(navigation, "trajectory", "imu_only")
    dist = _get(navigation, "map", "distance_to_world")
    return [
        ("calibration method", _get(chosen, "method"), ""),
        ("T_CL rotation error", _get(chosen, "errors", "rotation_error_deg"), "deg"),
        ("T_CL translation error", _get(chosen, "errors", "translation_error_mm"), "mm"),
        ("T_CL delta_t", _get(chosen, "errors", "delta_t_percent"), "%"),
        ("views accepted", _get(calibration, "calibration", "views", "accepted"), ""),
        ("distance travelled", _get(fused, "distance_m"), "m"),
        ("ATE fused (SE(3) aligned)", _get(fused, "ate_se3", "rmse"), "m"),
        ("ATE IMU only (SE(3) aligned)", _get(imu, "ate_se3", "rmse"), "m"),
        ("final error fused", _get(fused, "final_error_m"), "m"),
        (
            "NEES below 95% bound",
            _get(navigation, "trajectory", "nees", "fraction_inside_95"),
            "fraction",
        ),
        ("map points", _get(navigation, "map", "points"), ""),
        ("map mean distance to world", _get(dist, "mean_m"), "m"),
        ("map 95th pct distance", _get(dist, "p95_m"), "m"),
        (
            "map mean distance, aligned",
            _get(navigation, "map", "distance_to_world_aligned", "mean_m"),
            "m",
        ),
        ("stage wall time, both runs", stage_wall_s, "s"),
    ]


def format_value(value: Any) -> str:
    """How the table shows a figure: 4 significant digits, an en dash for none."""
    if value is None:
        return "–"
    if isinstance(value, float):
        return f"{value:.4g}"
    return str(value)


def demo(
    out: Annotated[
        Path, typer.Argument(help="Folder for the datasets, outputs and reports.")
    ] = Path("demo-out"),
) -> None:
    """Simulate a calibration and a 60 s navigation session and run every stage on them."""
    import json

    from hybridnav.datasets.atomic import write_text
    from hybridnav.pipeline.cli_run import execute

    console, stderr = Console(), Console(stderr=True)
    out.mkdir(parents=True, exist_ok=True)
    calibration_ds, navigation_ds = simulate(out / DATASETS, stderr)
    write_text(out / DEMO_CONFIG, RUN_CONFIG)
    config = out / DEMO_CONFIG
    results = execute([calibration_ds], out, config=config, console=stderr)
    calibration_yaml = out / CALIBRATION_NAME / "calibration.yaml"
    if not all(r.ok for r in results) or not calibration_yaml.is_file():
        raise typer.Exit(1)
    results = execute(
        [navigation_ds], out, config=config, calibration=calibration_yaml, console=stderr
    )
    if not all(r.ok for r in results):
        raise typer.Exit(1)
    metrics = [
        json.loads((out / n / "metrics.json").read_text(encoding="utf-8"))
        for n in (CALIBRATION_NAME, NAVIGATION_NAME)
    ]
    table = Table(title="hybridnav demo: key figures (from metrics.json)")
    table.add_column("figure")
    table.add_column("value", justify="right")
    table.add_column("unit")
    wall = sum(stage_wall_s(out / n) for n in (CALIBRATION_NAME, NAVIGATION_NAME))
    for label, value, unit in key_figures(*metrics, wall):
        table.add_row(label, format_value(value), unit)
    console.print(table)
    for name in (CALIBRATION_NAME, NAVIGATION_NAME):
        console.print(f"{name}: report {out / name / 'report.html'}", markup=False, soft_wrap=True)
        console.print(
            f"{name}: recording {out / name / 'recording.rrd'}", markup=False, soft_wrap=True
        )

"""``hybridnav inspect DATASET``: what a dataset holds and what is wrong with it.

Prints one table of sensors and one of problems (rich, stdout); ``--json``
writes the same report as JSON, atomically.  A dataset that cannot be read
raises ``DatasetError``, which ``cli.main`` prints as one line with a
non-zero exit: nothing is printed to stdout and no JSON file is written,
because the report is only shown once the whole dataset has been read.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer
from rich.console import Console
from rich.markup import escape
from rich.table import Table

if TYPE_CHECKING:
    from hybridnav.datasets.inspect import InspectReport
    from hybridnav.datasets.progress import Progress


def register(app: typer.Typer) -> None:
    """Add the ``inspect`` command to ``app``."""
    app.command("inspect")(inspect_command)


def inspect_command(
    dataset: Annotated[
        Path, typer.Argument(help="Native folder, ROS 1 .bag, ROS 2 bag folder or .mcap.")
    ],
    topics: Annotated[
        Path | None,
        typer.Option("--topics", help="Topic mapping YAML for bags (keys of BagOptions)."),
    ] = None,
    extrinsics: Annotated[
        Path | None,
        typer.Option("--extrinsics", help="T_BS per sensor: extrinsics YAML or URDF (bags)."),
    ] = None,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Also write the report as JSON to this file.")
    ] = None,
    decode_images: Annotated[
        bool,
        typer.Option(
            "--decode-images/--no-decode-images",
            help="Decode every image (finds corrupt files, checks sizes) or only check files.",
        ),
    ] = True,
) -> None:
    """Show what a dataset holds (per-sensor table) and every problem found."""
    from hybridnav.datasets.atomic import write_text
    from hybridnav.datasets.inspect import inspect_dataset
    from hybridnav.datasets.open import open_dataset
    from hybridnav.datasets.topics import BagOptions, load_bag_options

    options = load_bag_options(topics) if topics is not None else None
    if extrinsics is not None:
        options = (options or BagOptions()).model_copy(update={"extrinsics": extrinsics})
    ds = open_dataset(dataset, options)
    with _RichProgress() as progress:
        report = inspect_dataset(ds, decode_images=decode_images, progress=progress)
    if json_out is not None:
        write_text(json_out, report.to_json())
    _print_report(Console(), report)


class _RichProgress:
    """Progress bars on stderr while inspecting, only when stderr is a terminal."""

    def __init__(self) -> None:
        from rich.progress import Progress as RichBars

        self._bars = RichBars(console=Console(stderr=True), transient=True)
        self._live = sys.stderr.isatty()

    def __enter__(self) -> _RichProgress:
        if self._live:
            self._bars.start()
        return self

    def __exit__(self, *exc: object) -> None:
        if self._live:
            self._bars.stop()

    def __call__(self, total: int, description: str) -> Progress:
        from hybridnav.datasets.progress import Progress

        bars = self._bars
        task = bars.add_task(description, total=total or None)

        class _Bar(Progress):
            def advance(self, steps: int = 1) -> None:
                bars.advance(task, steps)

            def close(self) -> None:
                bars.remove_task(task)

        return _Bar()


def _safe(text: str, limit: int) -> str:
    """A name from the data (a bag's dataset name, a topic) safe for the terminal."""
    from hybridnav.datasets.limits import printable as bounded

    return bounded(text, limit)


def _fmt(value: float | None, spec: str = ".3g", unit: str = "") -> str:
    return "-" if value is None else f"{value:{spec}}{unit}"


def _table(title: str, columns: tuple[str, ...], rows: list[tuple[str, ...]]) -> Table:
    table = Table(title=title, title_justify="left")
    for i, column in enumerate(columns):
        table.add_column(column, justify="left" if i == 0 else "right", overflow="fold")
    for row in rows:
        table.add_row(*(escape(_safe(cell, 200)) for cell in row))
    return table


def _print_report(console: Console, report: InspectReport) -> None:
    stand = f", stand {report.stand}" if report.stand else ""
    truth = ", ".join(report.ground_truth) or "none"
    head = f"{report.kind} session ({report.source_format}{stand})"
    console.print(
        f"[bold]{escape(_safe(report.dataset, 200))}[/bold]: {escape(_safe(head, 200))}, "
        f"{_fmt(report.duration_s, '.1f', ' s')}, ground truth: {truth}"
    )
    sensors = report.sensors
    rows = [
        (s.name, s.kind, str(s.records), str(s.skipped), _fmt(s.rate_hz),
         _fmt(s.nominal_rate_hz), _fmt(s.duration_s, ".2f"), _fmt(s.largest_gap_s), str(s.gaps))
        for s in sensors
    ]  # fmt: skip
    columns = ("sensor", "kind", "records", "skipped", "rate Hz", "cfg Hz", "span s",
               "max gap s", "gaps")  # fmt: skip
    console.print(_table("sensors", columns, rows))
    lasers = [
        (s.name, str(s.beams), _fmt(s.return_fraction and 100 * s.return_fraction, ".1f"),
         str(s.no_return_beams), _fmt(s.range_min_m), _fmt(s.range_mean_m), _fmt(s.range_max_m))
        for s in sensors if s.kind == "laser"
    ]  # fmt: skip
    if lasers:
        columns = ("laser", "beams", "returns %", "no return", "min m", "mean m", "max m")
        console.print(_table("ranges", columns, lasers))
    cameras = [
        (s.name, "-" if s.image_size is None else f"{s.image_size[0]}x{s.image_size[1]}",
         s.image_type or "-", str(s.images_decoded), s.intrinsics or "-")
        for s in sensors if s.kind == "camera"
    ]  # fmt: skip
    if cameras:
        columns = ("camera", "size", "type", "decoded", "intrinsics from")
        console.print(_table("images", columns, cameras))
    imus = [
        (s.name, _fmt(s.gyro_norm_mean_rad_s), _fmt(s.accel_norm_mean_m_s2))
        for s in sensors
        if s.kind == "imu"
    ]
    if imus:
        console.print(_table("imu (means)", ("imu", "|gyro| rad/s", "|accel| m/s²"), imus))
    if not report.problems:
        console.print("no problems found")
        return
    rows = [
        (p.severity, p.sensor or "-", p.path if p.record is None else f"{p.path}: {p.record}",
         p.problem)
        for p in report.problems
    ]  # fmt: skip
    table = _table(f"problems ({len(report.problems)})", ("severity", "sensor", "where",
                   "problem"), rows)  # fmt: skip
    for column in table.columns:
        column.justify = "left"
    console.print(table)

"""``hybridnav eval REF EST [--format tum|kitti|euroc] [--align] [--out OUT]``.

evo's argument order (reference first) and evo's numbers (``reports.eval_trajectories``
calls evo): ATE RMSE printed in metres with 6 decimals, RPE, and with ``--out`` a JSON
and a small report with plots.  Everything is computed before anything is written.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated

import typer
from rich.console import Console


def evaluate(
    ref: Annotated[Path, typer.Argument(metavar="REF", help="Reference trajectory file.")],
    est: Annotated[Path, typer.Argument(metavar="EST", help="Estimated trajectory file.")],
    fmt: Annotated[
        str | None,
        typer.Option("--format", help="tum, kitti or euroc (default: detected per file)."),
    ] = None,
    align: Annotated[
        bool, typer.Option("--align", help="SE(3) Umeyama alignment (evo's --align).")
    ] = False,
    delta: Annotated[float, typer.Option("--delta", min=0, help="RPE segment length.")] = 1.0,
    delta_unit: Annotated[
        str, typer.Option("--delta-unit", help="RPE segment unit: f (frames) or m (metres).")
    ] = "f",
    out: Annotated[
        Path | None, typer.Option("--out", help="Folder for eval.json, eval.md, eval.html.")
    ] = None,
) -> None:
    """Score EST against REF: ATE and RPE as evo_ape / evo_rpe compute them."""
    from hybridnav.datasets.errors import ConfigError
    from hybridnav.reports.eval_trajectories import (
        DeltaUnit,
        EvalSettings,
        TrajectoryFormat,
        evaluate_files,
    )

    try:
        chosen = TrajectoryFormat(fmt) if fmt is not None else None
    except ValueError as exc:
        raise ConfigError("--format", f"{fmt!r} is not tum, kitti or euroc") from exc
    try:
        unit = DeltaUnit(delta_unit)
    except ValueError as exc:
        raise ConfigError("--delta-unit", f"{delta_unit!r} is not f or m") from exc
    settings = EvalSettings(align=align, delta=delta, delta_unit=unit)
    res = evaluate_files(ref, est, settings, chosen)
    console = Console(highlight=False)
    how = "aligned (SE(3))" if align else "not aligned"
    console.print(f"{res.pairs} pose pairs (by {res.pairing}), {how}", markup=False)
    console.print(f"ATE RMSE {res.ate_m['rmse']:.6f} m", markup=False)
    console.print(
        f"RPE RMSE {res.rpe_m['rmse']:.6f} m, {res.rpe_rot_deg['rmse']:.6f} deg "
        f"(delta {delta:g} {unit.value})",
        markup=False,
    )
    if out is not None:
        from hybridnav.reports.eval_report import write_eval

        write_eval(out, ref, est, res, settings)
        console.print(f"outputs in {out}", markup=False)


def register(app: typer.Typer) -> None:
    """Add ``eval`` to ``app``."""
    app.command("eval")(evaluate)

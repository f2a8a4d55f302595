"""The report's CSV files: the series behind its figures, for people who want the numbers."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
from hybridnav.reports.collect import Collected


def _write(frame: pd.DataFrame, path: Path) -> None:
    frame.to_csv(path, index=False, float_format="%.9g", lineterminator="\n")


def write_tables(c: Collected, folder: Path) -> list[str]:
    """Write every CSV that has data; return their file names."""
    written = []
    if c.evals:
        frames = [
            pd.DataFrame(
                {
                    "#timestamp [ns]": np.round(e.t_s * 1e9).astype(np.int64),
                    "estimate": e.name,
                    "ape_aligned_m": e.ape_aligned_m,
                    "ape_unaligned_m": e.ape_unaligned_m,
                }
            )
            for e in c.evals
        ]
        _write(pd.concat(frames, ignore_index=True), folder / "trajectory_errors.csv")
        written.append("trajectory_errors.csv")
    cons = c.consistency
    if cons is not None:
        frame = pd.DataFrame({"#timestamp [ns]": np.round(cons.t_s * 1e9).astype(np.int64)})
        frame["nees"] = cons.nees
        frame["nees_position"] = cons.nees_position
        for k, axis in enumerate("xyz"):
            frame[f"error_B_{axis}_m"] = cons.error_B[:, k]
        for k, axis in enumerate("xyz"):
            frame[f"sigma_B_{axis}_m"] = cons.sigma_B[:, k]
        _write(frame, folder / "nees.csv")
        written.append("nees.csv")
    cal = c.metrics["calibration"]
    if cal is not None and cal["methods"]:
        rows = [{"method": m["method"], **(m["errors"] or {})} for m in cal["methods"]]
        _write(pd.DataFrame(rows), folder / "calibration_errors.csv")
        written.append("calibration_errors.csv")
    if c.cost:
        rows = [{"stage": s, **v} for s, v in c.cost.items()]
        _write(pd.DataFrame(rows), folder / "cost.csv")
        written.append("cost.csv")
    return written

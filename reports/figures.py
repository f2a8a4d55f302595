"""The report's figures, drawn with matplotlib (Agg canvas, PNG).

Every function takes plain arrays or the report's evaluation objects and returns
a ``Figure``; ``save`` writes it.  Figures are made with matplotlib's object API
on an Agg canvas (no ``pyplot``, so no global state and no display needed).
Nothing here computes a metric: the numbers come from ``stages.fuse.metrics``,
``reports.calibration`` and the stages' JSON.
"""

from __future__ import annotations

import multiprocessing
from collections.abc import Callable
from pathlib import Path
from typing import Any

import cv2
import numpy as np
from hybridnav.datasets.errors import StageError
from hybridnav.reports.document import FigureRef
from hybridnav.stages.fuse.metrics import Consistency, TrajectoryErrors
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.figure import Figure

FIGURES = "figures"
"""Folder of the PNGs, beside the report."""

COLORS = {"gt": "#222222", "fused": "#1f77b4", "imu_only": "#d62728", "accepted": "#2ca02c"}
LABELS = {"gt": "ground truth", "fused": "fused", "imu_only": "IMU only"}


def save(fig: Figure, path: Path, dpi: int) -> None:
    """Write ``fig`` as PNG (no timestamp in the metadata, so reruns give the same bytes)."""
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=dpi, metadata={"Software": None})


def _figure(width: float = 7.5, height: float = 4.0, **kw: Any) -> tuple[Figure, Any]:
    fig = Figure(figsize=(width, height), layout="constrained")
    FigureCanvasAgg(fig)
    return fig, fig.subplots(**kw)


def sensor_rates(sensors: list[dict[str, Any]]) -> Figure:
    """Measured against configured rate, and the largest gap, of every sensor."""
    fig, (ax1, ax2) = _figure(7.5, 3.2, ncols=2)
    names = [s["name"] for s in sensors]
    x = np.arange(len(names))
    measured = [s.get("rate_hz") or 0.0 for s in sensors]
    nominal = [s.get("nominal_rate_hz") or 0.0 for s in sensors]
    ax1.bar(x - 0.2, nominal, 0.4, label="configured", color="#bbbbbb")
    ax1.bar(x + 0.2, measured, 0.4, label="measured", color=COLORS["fused"])
    ax1.set_xticks(x, names)
    ax1.set_ylabel("rate (Hz)")
    ax1.set_yscale("log")
    ax1.legend(fontsize=8)
    gaps = [s.get("largest_gap_s") or 0.0 for s in sensors]
    periods = [s.get("median_period_s") or 0.0 for s in sensors]
    ax2.bar(x - 0.2, periods, 0.4, label="median period", color="#bbbbbb")
    ax2.bar(x + 0.2, gaps, 0.4, label="largest gap", color=COLORS["imu_only"])
    ax2.set_xticks(x, names)
    ax2.set_ylabel("s")
    ax2.set_yscale("log")
    ax2.legend(fontsize=8)
    return fig


def trajectory_top(paths: dict[str, np.ndarray]) -> Figure:
    """Top view (x, y) of the truth, the fused and the IMU-only trajectories.

    The axes frame the truth and the fused estimate; a drifting IMU-only path leaves
    the frame rather than shrinking the others to a dot.
    """
    fig, ax = _figure(7.0, 6.0)
    for name in ("gt", "imu_only", "fused"):
        if name in paths:
            p = paths[name]
            ax.plot(p[:, 0], p[:, 1], color=COLORS[name], label=LABELS[name], lw=1.2)
            ax.plot(p[0, 0], p[0, 1], "o", color=COLORS[name], ms=4)
    framed = [paths[n] for n in ("gt", "fused") if n in paths] or list(paths.values())
    both = np.concatenate(framed)[:, :2]
    centre = 0.5 * (both.min(axis=0) + both.max(axis=0))
    half = 0.55 * max(float(np.max(both.max(axis=0) - both.min(axis=0))), 1.0)
    ax.set_xlim(centre[0] - half, centre[0] + half)
    ax.set_ylim(centre[1] - half, centre[1] + half)
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.grid(alpha=0.3)
    ax.legend()
    return fig


def error_over_time(evals: list[TrajectoryErrors]) -> Figure:
    """Position error (after SE(3) alignment) of every estimate over time, log scale."""
    fig, ax = _figure()
    t0 = min(float(e.t_s[0]) for e in evals)
    for e in evals:
        ax.plot(
            e.t_s - t0,
            np.maximum(e.ape_aligned_m, 1e-6),
            color=COLORS[e.name],
            label=f"{LABELS[e.name]} (aligned)",
        )
        ax.plot(
            e.t_s - t0,
            np.maximum(e.ape_unaligned_m, 1e-6),
            color=COLORS[e.name],
            ls="--",
            lw=0.8,
            label=f"{LABELS[e.name]} (not aligned)",
        )
    ax.set_yscale("log")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("position error (m)")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


def rotation_over_time(evals: list[TrajectoryErrors]) -> Figure:
    """Rotation error of every estimate over time, in the truth's frame (gauge-aligned)."""
    fig, ax = _figure()
    t0 = min(float(e.t_s[0]) for e in evals)
    for e in evals:
        ax.plot(e.t_s - t0, e.rotation_deg, color=COLORS[e.name], label=LABELS[e.name])
    ax.set_xlabel("time (s)")
    ax.set_ylabel("rotation error (deg)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


def error_envelope(c: Consistency) -> Figure:
    """Position error of the fused keyframes along the body axes with the ±3σ envelope."""
    fig, axes = _figure(7.5, 6.0, nrows=3, sharex=True)
    t = c.t_s - c.t_s[0]
    for k, (ax, axis) in enumerate(zip(axes, "xyz", strict=True)):
        s3 = 3.0 * c.sigma_B[:, k]
        ax.fill_between(t, -s3, s3, color=COLORS["fused"], alpha=0.2, label="±3σ")
        ax.plot(t, c.error_B[:, k], color=COLORS["fused"], lw=1.0, label="error")
        ax.set_ylabel(f"{axis}_B (m)")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8, loc="upper left")
    axes[-1].set_xlabel("time (s)")
    return fig


def rpe_bars(evals: list[TrajectoryErrors]) -> Figure:
    """RPE (RMSE of the translation part) per segment length, per estimate."""
    fig, ax = _figure(6.5, 3.6)
    segments = list(evals[0].summary["rpe_m"])
    x = np.arange(len(segments))
    width = 0.8 / len(evals)
    for k, e in enumerate(evals):
        vals = [(e.summary["rpe_m"][s] or {}).get("rmse", np.nan) for s in segments]
        ax.bar(
            x + (k - (len(evals) - 1) / 2) * width,
            vals,
            width,
            color=COLORS[e.name],
            label=LABELS[e.name],
        )
    ax.set_xticks(x, [f"{s} m" for s in segments])
    ax.set_yscale("log")
    ax.set_ylabel("RPE RMSE (m)")
    ax.grid(alpha=0.3, axis="y", which="both")
    ax.legend()
    return fig


def nees_plot(c: Consistency) -> Figure:
    """Pose NEES of every fused keyframe with the 95 % chi-square bounds (6 DoF)."""
    fig, ax = _figure()
    t = c.t_s - c.t_s[0]
    lo, hi = c.summary["two_sided_95"]
    ax.semilogy(t, np.maximum(c.nees, 1e-3), ".", ms=3, color=COLORS["fused"], label="NEES")
    ax.axhline(c.summary["bound_95"], color="k", ls="--", lw=1, label="95 % bound")
    ax.axhspan(lo, hi, color="#999999", alpha=0.15, label="95 % interval")
    ax.axhline(6.0, color="#555555", lw=0.8, label="expected (6)")
    ax.set_xlabel("time (s)")
    ax.set_ylabel("NEES")
    ax.grid(alpha=0.3, which="both")
    ax.legend(fontsize=8)
    return fig


MAP_RASTER_PX = 800
"""Pixels across the top-down map image (the figure's axes are ~600 px wide at 110 dpi)."""


def map_topdown(points: np.ndarray, rgb: np.ndarray, colored: np.ndarray, limit: int) -> Figure:
    """Top-down image of the map: camera colours where the camera saw, height elsewhere.

    The points are painted into an image (higher points over lower ones, camera-coloured
    over uncoloured, as a scatter plot would draw them) shown with ``imshow``: a scatter
    of 4·10^5 markers took a quarter of the report stage (docs/throughput.md).
    """
    fig, ax = _figure(7.0, 6.0)
    if len(points) > limit:
        keep = np.linspace(0, len(points) - 1, limit).astype(int)
        points, rgb, colored = points[keep], rgb[keep], colored[keep]
    order = np.argsort(points[:, 2], kind="stable")
    points, rgb, colored = points[order], rgb[order], colored[order]
    lo, hi = np.percentile(points[:, :2], [0.5, 99.5], axis=0)
    centre, half = 0.5 * (lo + hi), 0.55 * max(float(np.max(hi - lo)), 1.0)
    image = np.zeros((MAP_RASTER_PX, MAP_RASTER_PX, 4))
    cell = np.floor((points[:, :2] - (centre - half)) / (2 * half) * MAP_RASTER_PX).astype(int)
    inside = np.all((cell >= 0) & (cell < MAP_RASTER_PX), axis=1)
    grey = ~colored
    colours = np.ones((len(points), 4))
    if np.any(grey):
        z = points[grey, 2]
        span = max(float(np.ptp(z)), 1e-9)
        colours[grey] = colormaps["viridis"]((z - z.min()) / span)
    colours[colored, :3] = rgb[colored] / 255.0
    for layer in (grey & inside, colored & inside):  # later assignments paint over
        image[cell[layer, 1], cell[layer, 0]] = colours[layer]
    ax.imshow(
        image,
        extent=(centre[0] - half, centre[0] + half, centre[1] - half, centre[1] + half),
        origin="lower",
        interpolation="nearest",
    )
    ax.set_aspect("equal", adjustable="box")
    ax.set_xlabel("x (m)")
    ax.set_ylabel("y (m)")
    ax.set_title("camera colour where seen; uncoloured points by height", fontsize=9)
    return fig


def distance_histogram(hist: dict[str, list[float]], mean: float, p95: float) -> Figure:
    """Histogram of the distances from map points to the true surfaces."""
    fig, ax = _figure(6.5, 3.4)
    edges = np.asarray(hist["edges_m"]) * 1000.0
    ax.stairs(hist["counts"], edges, fill=True, color=COLORS["fused"], alpha=0.7)
    ax.axvline(mean * 1000.0, color="k", lw=1, label=f"mean {mean * 1000:.1f} mm")
    ax.axvline(p95 * 1000.0, color="k", ls="--", lw=1, label=f"95th pct {p95 * 1000:.1f} mm")
    ax.set_xlabel("distance to world.ply (mm; last bin collects the tail)")
    ax.set_ylabel("points")
    ax.legend()
    return fig


def cost_bars(cost: dict[str, dict[str, float | None]]) -> Figure:
    """Wall and CPU time and peak memory per stage."""
    fig, (ax1, ax2) = _figure(7.5, 3.2, ncols=2)
    stages = list(cost)
    x = np.arange(len(stages))
    ax1.bar(x - 0.2, [cost[s]["wall_s"] or 0 for s in stages], 0.4, label="wall", color="#888")
    ax1.bar(
        x + 0.2, [cost[s]["cpu_s"] or 0 for s in stages], 0.4, label="CPU", color=COLORS["fused"]
    )
    ax1.set_xticks(x, stages, rotation=30)
    ax1.set_ylabel("time (s)")
    ax1.legend(fontsize=8)
    ax2.bar(x, [cost[s]["peak_rss_mb"] or 0 for s in stages], 0.5, color=COLORS["accepted"])
    ax2.set_xticks(x, stages, rotation=30)
    ax2.set_ylabel("peak memory (MB)")
    return fig


def view_diagram(p_L: np.ndarray, accepted: np.ndarray, shares: dict[str, float]) -> Figure:
    """After paper Fig. 7: the laser feature points of every view, detected or rejected.

    ``p_L`` is (N, 3, 2): p2, p3, p4 of N views in the laser's scan plane (x forward,
    y left; NaN where a view has none); views the chosen method rejected are crosses.
    The bars on the right are each method's share of accepted views (the paper's
    horizontal lines: detected against rejected).
    """
    fig, (ax, bar) = _figure(7.5, 4.6, ncols=2, width_ratios=[3, 2])
    for ok, marker, label in ((True, "o", "accepted"), (False, "x", "rejected")):
        sel = accepted == ok
        for k, (name, shade) in enumerate((("p2", 1.0), ("p3", 0.75), ("p4", 0.5))):
            pts = p_L[sel, k]
            pts = pts[np.all(np.isfinite(pts), axis=1)]
            if len(pts) == 0:
                continue
            color = COLORS["accepted"] if ok else COLORS["imu_only"]
            ax.scatter(
                pts[:, 1],
                pts[:, 0],
                marker=marker,
                s=16,
                color=color,
                alpha=shade,
                label=f"{name} {label}",
            )
    ax.set_xlabel("y_L (m, left)")
    ax.set_ylabel("x_L (m, forward)")
    ax.invert_xaxis()
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(alpha=0.3)
    if ax.get_legend_handles_labels()[0]:
        ax.legend(fontsize=7, loc="best")
    names = list(shares)
    y = np.arange(len(names))
    vals = np.array([100.0 * shares[n] for n in names])
    bar.barh(y, vals, color=COLORS["accepted"], label="accepted")
    bar.barh(y, 100.0 - vals, left=vals, color=COLORS["imu_only"], label="rejected")
    for k, v in enumerate(vals):
        bar.text(2, k, f"{v:.0f} %", va="center", color="white", fontsize=8)
    bar.set_yticks(y, names)
    bar.set_xlim(0, 100)
    bar.set_xlabel("views (%)")
    bar.legend(fontsize=7, loc="lower right")
    return fig


def view_residuals(
    t_s: np.ndarray, series: dict[str, np.ndarray], accepted: np.ndarray, unit: str = ""
) -> Figure:
    """Per-view residuals of the calibration in one unit (one line per residual column)."""
    fig, ax = _figure()
    for name, values in series.items():
        ax.plot(t_s, values, ".-", lw=0.8, ms=4, label=name)
    rejected = ~accepted
    if np.any(rejected):
        for t in t_s[rejected]:
            ax.axvline(t, color=COLORS["imu_only"], alpha=0.15, lw=3)
    ax.set_xlabel("view time (s); red bands: rejected views")
    ax.set_ylabel(f"residual ({unit})" if unit else "residual")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    return fig


class FigureWriter:
    """Saves figures under ``figures/`` and returns references to them.

    Each figure is drawn and saved in a forked child process, ``workers`` at a time:
    matplotlib holds the GIL, its figures are independent, and drawing them was two
    thirds of the report stage's CPU time (docs/throughput.md).  ``close`` waits for them
    all.  In a daemonic process (a dask worker), which may not fork children, or with
    one worker, figures are drawn in place.
    """

    def __init__(self, root: Path, dpi: int, workers: int = 2) -> None:
        self.root = root
        self.dpi = dpi
        self.workers = workers if not multiprocessing.current_process().daemon else 1
        self._running: list[tuple[str, Any]] = []

    def add(self, name: str, draw: Callable[[], Figure], caption: str) -> FigureRef:
        path = self.root / FIGURES / f"{name}.png"
        if self.workers <= 1:
            save(draw(), path, self.dpi)
        else:
            while len(self._running) >= self.workers:
                self._wait(*self._running.pop(0))
            child = multiprocessing.get_context("fork").Process(
                target=lambda: save(draw(), path, self.dpi), name=f"figure {name}"
            )
            child.start()
            self._running.append((name, child))
        return FigureRef(f"{FIGURES}/{name}.png", caption)

    def _wait(self, name: str, child: Any) -> None:
        child.join()
        if child.exitcode != 0:
            raise StageError(f"figure {name}: drawing failed (exit code {child.exitcode})")

    def close(self) -> None:
        """Wait for every figure; raise ``StageError`` naming the first that failed."""
        running, self._running = self._running, []
        for name, child in running:
            self._wait(name, child)

    def thumbnail(self, source: Path, name: str, caption: str, width: int) -> FigureRef:
        """A reduced JPEG copy of an image file (calibration overlays are 1024 px PNGs of
        about 1 MB each; embedded as they are, they would make up most of report.html)."""
        image = cv2.imread(str(source), cv2.IMREAD_COLOR)
        if image is None:
            raise StageError(f"{source}: not a readable image")
        if image.shape[1] > width:
            height = round(image.shape[0] * width / image.shape[1])
            image = cv2.resize(image, (width, height), interpolation=cv2.INTER_AREA)
        ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 85])
        if not ok:
            raise StageError(f"{source}: could not encode a thumbnail")
        target = self.root / FIGURES / f"{name}.jpg"
        target.parent.mkdir(parents=True, exist_ok=True)
        target.write_bytes(data.tobytes())
        return FigureRef(f"{FIGURES}/{name}.jpg", caption)

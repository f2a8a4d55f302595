"""Simulated GNSS position fixes with outages, and their native folder ``gnss0/``.

The folder's format is defined (and read) in ``datasets.gnss``; the simulated
antenna is at the body origin, so ``T_BS`` is the identity.

Fixes come at ``rate_hz`` while satellites are visible; outages (urban
canyons, tunnels) alternate with visible periods at random.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hybridnav.datasets.gnss import GNSS_DIR, GNSS_HEADER
from hybridnav.datasets.yamlio import dump_yaml, matrix_to_yaml


@dataclass(frozen=True)
class GnssModel:
    """How fixes are simulated."""

    rate_hz: float = 1.0
    sigma_m: float = 1.0
    mean_visible_s: float = 45.0
    """Mean length of a period with fixes (exponential, at least 10 s)."""
    outage_s: tuple[float, float] = (10.0, 30.0)
    """Range of an outage's length (uniform)."""


def outage_windows(model: GnssModel, duration_s: float, rng: np.random.Generator) -> np.ndarray:
    """(K, 2) start and end (seconds) of the outages of a session of ``duration_s``."""
    windows, t = [], 0.0
    while t < duration_s:
        t += max(10.0, float(rng.exponential(model.mean_visible_s)))
        length = float(rng.uniform(*model.outage_s))
        windows.append((t, t + length))
        t += length
    return np.array(windows).reshape(-1, 2)


def visible(t: np.ndarray, windows: np.ndarray) -> np.ndarray:
    """Mask of the times ``t`` (seconds) that fall outside every outage."""
    inside = (t[:, None] >= windows[None, :, 0]) & (t[:, None] < windows[None, :, 1])
    return ~inside.any(axis=1)


class GnssWriter:
    """``gnss0/sensor.yaml`` and ``gnss0/data.csv``, appended fix block by fix block."""

    def __init__(self, root: Path, model: GnssModel) -> None:
        folder = root / GNSS_DIR
        folder.mkdir(parents=True, exist_ok=True)
        dump_yaml(
            folder / "sensor.yaml",
            {
                "sensor_type": "gnss",
                "rate_hz": model.rate_hz,
                "sigma_m": model.sigma_m,
                "frame": "W",
                "T_BS": matrix_to_yaml(np.eye(4)),
            },
        )
        self._fh = open(folder / "data.csv", "w", encoding="utf-8", newline="\n")  # noqa: SIM115
        self._fh.write(",".join(GNSS_HEADER) + "\n")
        self._sigma = model.sigma_m

    def write(self, t_ns: np.ndarray, p_W: np.ndarray) -> None:
        for t, p in zip(t_ns, p_W, strict=True):
            self._fh.write(f"{int(t)},{p[0]:.17g},{p[1]:.17g},{p[2]:.17g},{self._sigma:.17g}\n")

    def close(self) -> None:
        self._fh.close()

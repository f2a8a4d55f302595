"""Simulated GNSS position fixes with outages, and their native folder ``gnss0/``.

SPEC §4 has no GNSS sensor, so the navigation simulator defines one in the
style of the others (documented in docs/simulator.md):

* ``gnss0/sensor.yaml``: ``sensor_type: gnss``, ``rate_hz``, ``sigma_m`` (one-sigma
  noise per axis), ``frame: W`` and ``T_BS`` (the antenna on the body; the
  simulated antenna is at the body origin, so the identity);
* ``gnss0/data.csv``: ``#timestamp [ns],p_x [m],p_y [m],p_z [m],sigma [m]``, the
  antenna position in the dataset's world frame W (ENU, no geodetic
  coordinates), one row per fix; outages are simply missing rows.

Fixes come at ``rate_hz`` while satellites are visible; outages (urban
canyons, tunnels) alternate with visible periods at random.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hybridnav.datasets.csvio import read_csv_blocks
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.gnss import GnssFixes
from hybridnav.datasets.yamlio import dump_yaml, load_yaml, matrix_to_yaml

GNSS_DIR = "gnss0"
GNSS_HEADER = ("#timestamp [ns]", "p_x [m]", "p_y [m]", "p_z [m]", "sigma [m]")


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


def read_gnss(root: Path | str) -> GnssFixes | None:
    """The fixes of a native dataset's ``gnss0/`` folder, ``None`` when it has none.

    Raises:
        DatasetError: a malformed ``data.csv`` or ``sensor.yaml``.
    """
    folder = Path(root) / GNSS_DIR
    if not folder.is_dir():
        return None
    config = load_yaml(folder / "sensor.yaml")
    if not isinstance(config, dict) or config.get("frame", "W") != "W":
        raise DatasetError(folder / "sensor.yaml", "fixes must be given in the world frame W")
    t, rows = [], []
    for block in read_csv_blocks(folder / "data.csv", len(GNSS_HEADER)):
        t.append(block.t_ns)
        rows.append(np.asarray(block.values))
    if not t:
        return GnssFixes(np.zeros(0, np.int64), np.zeros((0, 3)), config.get("sigma_m"))
    values = np.concatenate(rows)
    sigma = float(np.median(values[:, 3])) if values.shape[0] else config.get("sigma_m")
    return GnssFixes(np.concatenate(t), values[:, :3], sigma)

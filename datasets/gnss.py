"""Satellite position fixes in the local world frame W, and their native folder ``gnss0/``.

GNSS is a stream of the dataset (``Dataset.gnss``) like the others: native folders
carry it in ``gnss0/`` and bags as ``sensor_msgs/NavSatFix`` (``datasets.rosbag``,
converted to ENU by ``datasets.geodetic``).  The native folder (SPEC §4 has no GNSS
sensor; defined in the style of the others):

* ``gnss0/sensor.yaml``: ``sensor_type: gnss``, ``rate_hz``, ``sigma_m`` (one-sigma
  noise per axis), ``frame: W`` and ``T_BS`` (the antenna on the body);
* ``gnss0/data.csv``: ``#timestamp [ns],p_x [m],p_y [m],p_z [m],sigma [m]``, the
  antenna position in the dataset's world frame W (ENU), one row per fix; outages
  are simply missing rows.

hybridnav converts geodetic coordinates only at the reader: everything past it
sees positions in W.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hybridnav.datasets.csvio import read_csv_blocks
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.yamlio import load_yaml

GNSS_DIR = "gnss0"
GNSS_HEADER = ("#timestamp [ns]", "p_x [m]", "p_y [m]", "p_z [m]", "sigma [m]")


@dataclass(frozen=True)
class GnssFixes:
    """Position fixes of the GNSS antenna in W (ENU, z up), one row per fix."""

    t_ns: np.ndarray
    """int64, shape (N,), strictly increasing."""
    p_W: np.ndarray
    """(N, 3) positions, metres."""
    sigma_m: float | None = None
    """One-sigma position noise per axis when the source states it; ``None`` = unknown."""

    def __len__(self) -> int:
        return int(self.t_ns.shape[0])

    def subset(self, mask: np.ndarray) -> GnssFixes:
        """The fixes selected by a boolean mask (or index array), same noise."""
        return GnssFixes(self.t_ns[mask], self.p_W[mask], self.sigma_m)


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

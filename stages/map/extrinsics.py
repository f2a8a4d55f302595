"""Where each laser sits on the body, as the run used it (``--calibration`` or ``T_BS``).

Every laser is placed by ``datasets.placement.place_laser``, the rule the fuse
stage uses too (docs/interfaces.md, "Laser placement"), so the map is the cloud the
trajectory was estimated with.
"""

from __future__ import annotations

import numpy as np
from hybridnav.datasets.calibration_file import Calibration
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.placement import place_laser


def laser_mounts(
    ds: Dataset, names: tuple[str, ...], calibration: Calibration | None
) -> tuple[dict[str, np.ndarray], list[str]]:
    """``T_B_L`` of the lasers ``names`` and a note per laser saying where it came from.

    Lasers without any placement (no ``T_BS``, not the calibrated one) are left out and
    noted, so that a mapping of the others still runs.
    """
    mounts: dict[str, np.ndarray] = {}
    notes: list[str] = []
    for name in names:
        placement = place_laser(ds, name, calibration)
        notes.append(placement.note)
        if placement.T_B_L is not None:
            mounts[name] = placement.T_B_L
    return mounts, notes

"""Where each laser sits on the body, as the run used it (``--calibration`` or ``T_BS``).

The fuse stage places the calibrated laser by ``T_B_L = T_B_C · T_CL`` when a
``calibration.yaml`` is given and falls back to the ``sensor.yaml`` ``T_BS``
(docs/interfaces.md, "Laser placement"); the map and the rerun recording must place it the
same way, or the map would not be the cloud the trajectory was estimated with.
"""

from __future__ import annotations

import numpy as np
from hybridnav.datasets.calibration_file import Calibration
from hybridnav.datasets.dataset import Dataset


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
        if calibration is not None and name == calibration.laser:
            if calibration.camera in ds.cameras:
                T_B_C = np.asarray(ds.cameras[calibration.camera].T_BS)
                mounts[name] = T_B_C @ calibration.T_C_L
                notes.append(f"{name} placed by T_B_C·T_CL of the calibration")
                continue
            notes.append(f"{name}: no camera {calibration.camera} for the calibration's T_CL")
        T_BS = ds.lasers[name].T_BS
        if T_BS is None:
            notes.append(f"{name} left out: no T_BS and no calibration places it")
            continue
        mounts[name] = np.asarray(T_BS)
        notes.append(f"{name} placed by its sensor.yaml T_BS")
    return mounts, notes

"""Where a laser sits on the body: the one rule the fuse stage, the map and the recording share.

A laser that a ``calibration.yaml`` calibrates against a camera of the dataset is
placed by ``T_B_L = T_B_C · T_CL`` (the camera's ``T_BS`` and the calibrated
extrinsic); any other laser by its own ``sensor.yaml`` ``T_BS`` (the nominal
mounting).  The map must be the cloud the trajectory was estimated with, so every
stage asks this module rather than composing the transforms itself.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from hybridnav.datasets.calibration_file import Calibration
from hybridnav.datasets.dataset import Dataset


@dataclass(frozen=True)
class LaserPlacement:
    """``T_B_L`` of one laser (``None``: nothing places it) and where it came from."""

    T_B_L: np.ndarray | None
    calibrated: bool
    """Placed through the calibration's ``T_CL`` (else by ``T_BS``, or not at all)."""
    note: str


def place_laser(ds: Dataset, laser: str, calibration: Calibration | None) -> LaserPlacement:
    """The placement of ``laser`` (a name in ``ds.lasers``) by the rule above."""
    if calibration is not None and laser == calibration.laser:
        if calibration.camera in ds.cameras:
            T_B_C = np.asarray(ds.cameras[calibration.camera].T_BS)
            return LaserPlacement(
                T_B_C @ calibration.T_C_L, True, f"{laser} placed by T_B_C·T_CL of the calibration"
            )
        missing = f"{laser}: no camera {calibration.camera} for the calibration's T_CL, "
    else:
        missing = ""
    T_BS = ds.lasers[laser].T_BS
    if T_BS is None:
        return LaserPlacement(
            None, False, f"{missing}{laser}: no T_BS and no calibration places it"
        )
    return LaserPlacement(
        np.asarray(T_BS), False, f"{missing}{laser} placed by its sensor.yaml T_BS"
    )

"""The initial state as ``fuse_metrics.json`` reports it: how it was found, its quality, and
(when the dataset has one) the truth at the same instant, so that a report shows both."""

from __future__ import annotations

import numpy as np
from hybridnav.datasets.groundtruth import StateTrajectory
from hybridnav.stages.fuse.initialise import InitialState
from scipy.spatial.transform import Rotation


def initial_state_metrics(init: InitialState, truth: StateTrajectory | None) -> dict:
    """``initial_state`` of ``fuse_metrics.json``."""
    out: dict = {
        "start": init.start,
        "static": init.static,
        "quality": dict(init.quality),
        "notes": list(init.notes),
    }
    if truth is None or len(truth) < 2:
        return out
    T = truth.poses_at(np.array([init.t_ns]))[0]
    ypr = Rotation.from_matrix(T[:3, :3]).as_euler("ZYX", degrees=True)
    i = min(int(np.searchsorted(truth.t_ns, init.t_ns)), len(truth) - 1)
    speed = float(np.linalg.norm(truth.v_W_B[i]))
    q = init.quality
    out["truth"] = {
        "roll_deg": round(float(ypr[2]), 4),
        "pitch_deg": round(float(ypr[1]), 4),
        "speed_m_s": round(speed, 4),
    }
    out["error"] = {
        "roll_deg": round(abs(q["roll_deg"] - float(ypr[2])), 4),
        "pitch_deg": round(abs(q["pitch_deg"] - float(ypr[1])), 4),
        "speed_m_s": round(abs(q["speed_m_s"] - speed), 4),
    }
    return out

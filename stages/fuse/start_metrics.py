"""The initial state as ``fuse_metrics.json`` reports it: how it was found, its quality, and
(when the dataset has one) the truth at the same instant, so that a report shows both."""

from __future__ import annotations

import numpy as np
from hybridnav.datasets.groundtruth import StateTrajectory
from hybridnav.stages.fuse.initialise import InitialState
from scipy.spatial.transform import Rotation


def _state(T_W_B: np.ndarray, v_W: np.ndarray) -> dict:
    ypr = Rotation.from_matrix(T_W_B[:3, :3]).as_euler("ZYX", degrees=True)
    return {
        "roll_deg": round(float(ypr[2]), 4),
        "pitch_deg": round(float(ypr[1]), 4),
        "speed_m_s": round(float(np.linalg.norm(v_W)), 4),
    }


def initial_state_metrics(
    init: InitialState,
    solved_pose: np.ndarray,
    solved_velocity: np.ndarray,
    truth: StateTrajectory | None,
) -> dict:
    """``initial_state`` of ``fuse_metrics.json``: the initialisation's estimate (``quality``),
    the first keyframe as the whole solve left it (``solved``) and, with a truth, both
    errors."""
    out: dict = {
        "start": init.start,
        "static": init.static,
        "quality": dict(init.quality),
        "solved": _state(solved_pose, solved_velocity),
        "notes": list(init.notes),
    }
    if truth is None or len(truth) < 2:
        return out
    i = min(int(np.searchsorted(truth.t_ns, init.t_ns)), len(truth) - 1)
    true = _state(truth.poses_at(np.array([init.t_ns]))[0], truth.v_W_B[i])
    out["truth"] = true

    def error(estimate: dict) -> dict:
        return {k: round(abs(estimate[k] - true[k]), 4) for k in true}

    out["error"] = error(init.quality)
    out["solved_error"] = error(out["solved"])
    return out

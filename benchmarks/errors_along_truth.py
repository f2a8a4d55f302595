"""Keyframe errors of a fused trajectory against the simulator's truth, in the truth's
street frame: along and across the direction of travel, height, and roll / pitch / yaw.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.errors_along_truth OUT_DIR DATASET [--from T0]
[--to T1]``, ``OUT_DIR`` the fuse stage's folder (``trajectory_fused.tum``), ``DATASET``
the native session, ``T0``/``T1`` seconds from the first keyframe (default: all).

evo gives one number per trajectory; where a map figure comes from needs the error's
direction over time: a heading that turns on one street, a height that climbs on another.
The rotation error is the body-frame rotation vector of ``R_true⁻¹ R_est`` (mrad).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
from hybridnav.benchmarks.bench_fuse import _yaw
from hybridnav.datasets.native import open_native
from scipy.spatial.transform import Rotation


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("out", type=Path)
    parser.add_argument("dataset", type=Path)
    parser.add_argument("--from", dest="t0", type=float, default=-np.inf)
    parser.add_argument("--to", dest="t1", type=float, default=np.inf)
    args = parser.parse_args()
    est = np.loadtxt(args.out / "trajectory_fused.tum", ndmin=2)
    t_ns = np.round(est[:, 0] * 1e9).astype(np.int64)
    truth = open_native(args.dataset).ground_truth.states.poses_at(t_ns)
    error = est[:, 1:4] - truth[:, :3, 3]
    forward = truth[:, :3, 0] * [1.0, 1.0, 0.0]
    forward /= np.linalg.norm(forward, axis=1, keepdims=True)
    left = np.column_stack([-forward[:, 1], forward[:, 0], np.zeros(len(forward))])
    R_est = Rotation.from_quat(est[:, 4:8])
    d_rot = (Rotation.from_matrix(truth[:, :3, :3]).inv() * R_est).as_rotvec()
    heading = np.degrees(_yaw(truth[:, :3, :3]))
    steps = np.linalg.norm(np.diff(truth[:, :3, 3], axis=0), axis=1) / (np.diff(t_ns) * 1e-9)
    speed = np.r_[0.0, steps]
    s = (t_ns - t_ns[0]) * 1e-9
    print(
        "  k      t        x        y  heading    v |   along  across       z mm |"
        "  roll  pitch    yaw mrad"
    )
    for k in np.flatnonzero((s >= args.t0) & (s <= args.t1)):
        print(
            f"{k:3d} {s[k]:6.1f} {truth[k, 0, 3]:8.1f} {truth[k, 1, 3]:8.1f} {heading[k]:8.1f} "
            f"{speed[k]:4.1f} | {1e3 * error[k] @ forward[k]:7.1f} "
            f"{1e3 * error[k] @ left[k]:7.1f} {1e3 * error[k, 2]:7.1f}    | "
            f"{1e3 * d_rot[k, 0]:5.2f} {1e3 * d_rot[k, 1]:6.2f} {1e3 * d_rot[k, 2]:6.2f}"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())

"""``hybridnav eval REF EST`` equals ``evo_ape``/``evo_rpe`` on the same files.

evo does not ship its KITTI_00 test trajectories in the wheel, so the test writes
evo-like ones: a KITTI-00-sized drive in the camera frame (x right, y down, z ahead),
with an estimate that drifts in scale and heading and is noisy; plus TUM and EuRoC
files with stamps 4 ms apart, to check evo's time pairing is the one used.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import zipfile
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

EVO = "import sys; from evo.cli.entry_points import {0}; sys.argv[0] = 'evo_{0}'; sys.exit({0}())"


def _drive(n: int, seed: int) -> tuple[np.ndarray, np.ndarray]:
    """Headings and ground positions of a drive with straights and turns."""
    rng = np.random.default_rng(seed)
    turn = np.repeat(rng.choice([0.0, 0.03, -0.03], size=n // 50 + 1), 50)[:n]
    yaw = np.cumsum(turn)
    step = 1.0 + 0.2 * np.sin(np.arange(n) / 40)
    xz = np.cumsum(np.c_[np.sin(yaw), np.cos(yaw)] * step[:, None], axis=0)
    return yaw, xz


def _poses(yaw: np.ndarray, xz: np.ndarray, height: np.ndarray, pitch: np.ndarray) -> np.ndarray:
    R = Rotation.from_euler("yx", np.c_[yaw, pitch]).as_matrix()
    t = np.c_[xz[:, 0], height, xz[:, 1]]
    T = np.tile(np.eye(4), (len(yaw), 1, 1))
    T[:, :3, :3], T[:, :3, 3] = R, t
    return T


@pytest.fixture(scope="module")
def files(tmp_path_factory) -> Path:
    d = tmp_path_factory.mktemp("eval")
    n = 1200
    rng = np.random.default_rng(11)
    yaw, xz = _drive(n, 3)
    ref = _poses(yaw, xz, np.zeros(n), np.zeros(n))
    drift = np.linspace(0, 0.08, n)
    xz_est = 1.012 * xz + np.cumsum(rng.normal(0, 0.03, (n, 2)), axis=0)
    est = _poses(yaw + drift, xz_est, rng.normal(0, 0.05, n), rng.normal(0, 0.003, n))
    np.savetxt(d / "KITTI_00_gt.txt", ref[:, :3, :].reshape(n, 12), fmt="%.9e")
    np.savetxt(d / "KITTI_00_ORB.txt", est[:, :3, :].reshape(n, 12), fmt="%.9e")
    np.savetxt(d / "KITTI_short.txt", est[:-5, :3, :].reshape(n - 5, 12), fmt="%.9e")
    t = 1.0e9 + np.arange(n) * 0.1
    for name, T, stamps in (("ref.tum", ref, t), ("est.tum", est, t + 0.004)):
        q = Rotation.from_matrix(T[:, :3, :3]).as_quat()
        np.savetxt(d / name, np.c_[stamps, T[:, :3, 3], q], fmt="%.9f")
    q = Rotation.from_matrix(ref[:, :3, :3]).as_quat()[:, [3, 0, 1, 2]]
    header = "#timestamp [ns]," + ",".join(
        [f"p_RS_R_{a} [m]" for a in "xyz"] + [f"q_RS_{a} []" for a in "wxyz"]
    )
    rows = [f"{round(s * 1e9)}," + ",".join(f"{v:.9f}" for v in (*p, *qq))
            for s, p, qq in zip(t, ref[:, :3, 3], q, strict=True)]  # fmt: skip
    (d / "gt.csv").write_text(header + "\n" + "\n".join(rows) + "\n")
    return d


def _evo(tool: str, mode: str, *args: str, cwd: Path) -> dict[str, float]:
    target = cwd / f"{tool}-{abs(hash(args))}.zip"
    env = {**os.environ, "HOME": str(cwd), "MPLBACKEND": "Agg"}
    subprocess.run(
        [sys.executable, "-c", EVO.format(tool), mode, *args, "--no_warnings",
         "--save_results", str(target)],
        check=True, capture_output=True, cwd=cwd, env=env, timeout=300,
    )  # fmt: skip
    with zipfile.ZipFile(target) as z:
        return json.loads(z.read("stats.json"))


def _ours(*args: str, cwd: Path) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "hybridnav.pipeline.cli", "eval", *args],
        capture_output=True, text=True, cwd=cwd, timeout=300,
    )  # fmt: skip


def _same(ours: dict[str, float], evo: dict[str, float]) -> None:
    for key, value in evo.items():
        assert ours[key] == pytest.approx(value, rel=1e-9, abs=0), key


@pytest.mark.parametrize("align", [False, True])
@pytest.mark.parametrize(
    ("mode", "ref", "est"),
    [("kitti", "KITTI_00_gt.txt", "KITTI_00_ORB.txt"), ("tum", "ref.tum", "est.tum"),
     ("euroc", "gt.csv", "est.tum")],
)  # fmt: skip
def test_eval_equals_evo(files: Path, mode: str, ref: str, est: str, align: bool) -> None:
    out = files / f"out-{mode}-{align}"
    flag = ["--align"] if align else []
    proc = _ours(ref, est, "--out", str(out), *flag, cwd=files)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "eval.json").read_text())
    assert doc["formats"]["reference"] == mode  # detected, no --format given
    assert doc["pairing"] == ("index" if mode == "kitti" else "time")
    a = ["-a"] if align else []
    ape = _evo("ape", mode, ref, est, *a, cwd=files)
    _same(doc["ate_m"], ape)
    _same(doc["rpe_m"], _evo("rpe", mode, ref, est, *a, cwd=files))
    if mode == "kitti":  # the rotation figures once per alignment (evo is slow to start)
        rot = _evo("rpe", mode, ref, est, *a, "-r", "angle_deg", cwd=files)
        _same(doc["rpe_rot_deg"], rot)
        _same(doc["ate_rot_deg"], _evo("ape", mode, ref, est, *a, "-r", "angle_deg", cwd=files))
    assert f"ATE RMSE {ape['rmse']:.6f} m" in proc.stdout
    assert doc["pairs"] == 1200
    for name in ("eval.md", "eval.html", "figures/eval_paths.png", "figures/eval_errors.png"):
        assert (out / name).stat().st_size > 500, name


def test_rpe_in_metres_equals_evo(files: Path) -> None:
    out = files / "out-rpe-m"
    args = ("KITTI_00_gt.txt", "KITTI_00_ORB.txt", "--delta", "100", "--delta-unit", "m")
    proc = _ours(*args, "--out", str(out), cwd=files)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "eval.json").read_text())
    evo = _evo("rpe", "kitti", "KITTI_00_gt.txt", "KITTI_00_ORB.txt", "--delta", "100",
               "--delta_unit", "m", cwd=files)  # fmt: skip
    _same(doc["rpe_m"], evo)


def test_alignment_changes_the_answer(files: Path) -> None:
    """Negative control: aligned and unaligned ATE differ, so the test above can fail."""
    a = json.loads((files / "out-kitti-True" / "eval.json").read_text())["ate_m"]["rmse"]
    b = json.loads((files / "out-kitti-False" / "eval.json").read_text())["ate_m"]["rmse"]
    assert abs(a - b) / b > 0.05


def test_bad_pairs_give_one_line_and_write_nothing(files: Path) -> None:
    out = files / "out-bad"
    proc = _ours("KITTI_00_gt.txt", "KITTI_short.txt", "--out", str(out), cwd=files)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and "KITTI_short.txt" in proc.stderr
    assert "1195 poses" in proc.stderr and not out.exists()
    proc = _ours("KITTI_00_gt.txt", "est.tum", cwd=files)
    assert proc.returncode == 2 and "cannot pair" in proc.stderr

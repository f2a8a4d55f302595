"""Hand-made stage outputs of one small navigation run, and helpers to check a report.

The report is built here from files written the way each stage writes them
(SPEC section 6, docs/interfaces.md), without running any other stage, so that the
report's own logic is tested alone; the demo tests cover the real chain.
"""

from __future__ import annotations

import json
import os
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import pytest
from hybridnav.datasets.geometry import make_T, so3_exp
from hybridnav.datasets.inspect import inspect_dataset
from hybridnav.datasets.layout import DatasetInfo
from hybridnav.datasets.native import open_native
from hybridnav.datasets.native_writer import NativeWriter
from hybridnav.datasets.sensors import CameraConfig, ImuConfig, LaserConfig
from hybridnav.datasets.yamlio import dump_yaml, matrix_to_yaml
from hybridnav.reports.config import ReportConfig
from hybridnav.reports.stage import STAGE
from hybridnav.stages.contract import StageContext, StageRecord
from hybridnav.stages.map.cloud import MapCloud, write_ply
from scipy.spatial.transform import Rotation

REPO = Path(__file__).resolve().parents[2]
ARTIFACTS = REPO / "test-artifacts"
CHROMIUM = shutil.which("chromium") or "/usr/bin/chromium"

T_B_C = make_T(np.array([[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]]), [0.3, 0, 0.5])
T_C_L_TRUE = make_T(
    np.array([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]]) @ so3_exp([0.03, -0.01, 0]),
    [0.03, 0.14, -0.04],
)
T_C_L_EST = make_T(T_C_L_TRUE[:3, :3] @ so3_exp([0.002, 0.0, 0.001]), [0.032, 0.139, -0.043])


@dataclass(frozen=True)
class Run:
    """A dataset and its ``OUT/<dataset>/`` with every upstream output in place."""

    root: Path
    out_dir: Path
    calibration: Path


def tum_rows(t: np.ndarray, p: np.ndarray, R: Rotation) -> str:
    q = R.as_quat()
    return "".join(
        f"{ti:.9f} " + " ".join(f"{v:.9f}" for v in (*pi, *qi)) + "\n"
        for ti, pi, qi in zip(t, p, q, strict=True)
    )


def _dataset(root: Path) -> None:
    rng = np.random.default_rng(3)
    cam = CameraConfig(
        resolution=(320, 240), intrinsics=(250.0, 250.0, 159.5, 119.5), rate_hz=10.0, T_BS=T_B_C
    )
    laser = LaserConfig(
        angle_min=-2.0,
        angle_increment=0.01,
        num_beams=401,
        range_min=0.1,
        range_max=30.0,
        time_increment=1e-5,
        rate_hz=20.0,
        T_BS=T_B_C @ T_C_L_TRUE,
    )
    imu = ImuConfig(
        gyroscope_noise_density=1e-4,
        gyroscope_random_walk=1e-5,
        accelerometer_noise_density=1e-3,
        accelerometer_random_walk=1e-4,
        rate_hz=100.0,
    )
    with NativeWriter(root, DatasetInfo(name="handmade", kind="navigation")) as w:
        c = w.camera("cam0", cam)
        for k in range(20):
            img = cv2.resize(
                rng.integers(0, 255, (24, 32, 3), dtype=np.uint8),
                (320, 240),
                interpolation=cv2.INTER_NEAREST,
            )
            c.write(k * 100_000_000, img)
        s = w.laser("scan0", laser)
        for k in range(40):
            s.write(k * 50_000_000, (5.0 + rng.normal(0, 0.01, 401)).astype(np.float32))
        i = w.imu("imu0", imu)
        t = np.arange(0, 200) * 10_000_000
        i.write(t, np.zeros((200, 3)), np.tile([0.0, 0.0, 9.81], (200, 1)))
        w.ground_truth().write_calibration(T_C_L_TRUE)


def _calibration(folder: Path) -> Path:
    folder.mkdir(parents=True)
    cov = np.diag([1e-6, 2e-6, 1e-6, 4e-6, 2.5e-4, 1e-6])
    for name, T, method in (
        ("calibration.yaml", T_C_L_EST, "joint"),
        ("calibration_hoang.yaml", make_T(T_C_L_EST[:3, :3], [0.05, 0.13, -0.06]), "hoang"),
    ):
        dump_yaml(
            folder / name,
            {
                "T_CL": matrix_to_yaml(T),
                "covariance": matrix_to_yaml(cov),
                "method": method,
                "views": {"total": 6, "used": 4, "rejected": 2},
                "residuals": {"laser_rms_m": 0.004, "reprojection_rms_px": 0.3},
                "camera": "cam0",
                "laser": "scan0",
            },
        )
    rows = [
        "#timestamp [ns],accepted,reason,target_fit_rms [px],p2_x [m],p2_y [m],p3_x [m],"
        "p3_y [m],p4_x [m],p4_y [m],p23 [m],pB3 [m],accepted_joint,accepted_hoang,"
        "residual_joint,residual_hoang"
    ]
    for k in range(6):
        ok = int(k not in (2, 5))
        x = 1.5 + 0.2 * k
        rows.append(
            f"{k * 1_000_000_000},{ok},{'' if ok else 'ring out of image'},"
            f"{0.2 + 0.05 * k},{x},0.3,{x},0.0,{x + 0.1},-0.3,0.3,0.4,{ok},"
            f"{int(k != 2)},{0.9 + 0.01 * k},{3.0 + k}"
        )
    (folder / "calibration_views.csv").write_text("\n".join(rows) + "\n")
    methods = {
        "joint": {
            "dp23_mean_m": -0.0021,
            "dpB3_mean_m": 0.0035,
            "laser_points_detected": 400,
            "laser_points_rejected": 12,
            "laser_rms_m": 0.004,
            "reprojection_rms_px": 0.3,
            "error_over_sigma": [0.5, -1.2, 0.1, 0.3, 2.1, -0.4],
            "warnings": [],
        },
        "hoang": {"dp23_mean_m": -0.062, "dpB3_mean_m": -0.086, "warnings": ["p4 guessed"]},
    }
    (folder / "calibrate_metrics.json").write_text(json.dumps({"methods": methods}))
    (folder / "overlays").mkdir()
    cv2.imwrite(str(folder / "overlays" / "0.png"), np.full((60, 80, 3), 200, np.uint8))
    return folder / "calibration.yaml"


EARLIER = tuple(
    StageRecord(stage, wall, 1.5 * wall, 100.0 + wall, 2.0, (f"{stage} note",))
    for stage, wall in (("ingest", 0.5), ("fuse", 3.0), ("map", 1.0))
)
"""What the runner would hand the report stage of the handmade run."""


def _outputs(ds_root: Path, out_dir: Path) -> None:
    out_dir.mkdir(parents=True)
    ds = open_native(ds_root)
    (out_dir / "inspect.json").write_text(inspect_dataset(ds).to_json())
    rng = np.random.default_rng(5)
    t = np.arange(0.0, 20.0, 0.05)
    p = np.column_stack([2.0 * t, 3.0 * np.sin(0.2 * t), np.zeros_like(t)])
    R = Rotation.from_euler("z", 0.1 * np.sin(0.3 * t)[:, None])
    (out_dir / "trajectory_gt.tum").write_text(tum_rows(t, p, R))
    kf = slice(0, None, 10)
    p_f = p[kf] + rng.normal(0.0, 0.05, p[kf].shape)
    (out_dir / "trajectory_fused.tum").write_text(tum_rows(t[kf], p_f, R[kf]))
    (out_dir / "trajectory_fused_dense.tum").write_text(tum_rows(t, p, R))
    p_i = p + np.column_stack([0.02 * t**2, 0.01 * t**2, np.zeros_like(t)])
    (out_dir / "trajectory_imu_only.tum").write_text(tum_rows(t, p_i, R))
    cov = np.diag([1e-4, 1e-4, 1e-4, 2.5e-3, 2.5e-3, 2.5e-3]).ravel()
    lines = ["#timestamp [ns]," + ",".join(f"c{i}" for i in range(36))]
    lines += [f"{round(ti * 1e9)}," + ",".join(f"{v:.9g}" for v in cov) for ti in t[kf]]
    (out_dir / "trajectory_fused_cov.csv").write_text("\n".join(lines) + "\n")
    (out_dir / "fuse_metrics.json").write_text(json.dumps({"factors": {"imu": 39, "hybrid": 120}}))
    pts = rng.uniform(-5, 5, (2000, 3))
    colored = pts[:, 0] > 0
    write_ply(
        out_dir / "map.ply", MapCloud(pts, rng.integers(0, 255, (2000, 3), dtype=np.uint8), colored)
    )
    counts, edges = np.histogram(np.abs(rng.normal(0, 0.01, 2000)), bins=10)
    (out_dir / "map_metrics.json").write_text(
        json.dumps(
            {
                "trajectory": "trajectory_fused_dense.tum",
                "voxel_size_m": 0.05,
                "points": 2000,
                "colored_points": int(colored.sum()),
                "colored_fraction": float(colored.mean()),
                "distance_to_world": {
                    "mean_m": 0.008,
                    "p95_m": 0.02,
                    "histogram": {"edges_m": edges.tolist(), "counts": counts.tolist()},
                },
            }
        )
    )


def build_report(
    run: Run, config: ReportConfig | None = None, earlier: tuple[StageRecord, ...] = EARLIER
) -> None:
    """Run the report stage the way the runner does (a work folder, then moved into place)."""
    work = run.out_dir / ".work" / "report-test"
    shutil.rmtree(work, ignore_errors=True)
    work.mkdir(parents=True)
    ctx = StageContext(
        dataset=open_native(run.root),
        out_dir=run.out_dir,
        work_dir=work,
        config=config or ReportConfig(),
        calibration=run.calibration,
        earlier=earlier,
    )
    STAGE.run(ctx)
    for path in sorted(p for p in work.rglob("*") if p.is_file()):
        target = run.out_dir / path.relative_to(work)
        target.parent.mkdir(parents=True, exist_ok=True)
        path.replace(target)
    shutil.rmtree(work)


@pytest.fixture(scope="session")
def handmade(tmp_path_factory: pytest.TempPathFactory) -> Run:
    base = tmp_path_factory.mktemp("handmade")
    _dataset(base / "handmade")
    calibration = _calibration(base / "calib-out" / "calib")
    run = Run(base / "handmade", base / "out" / "handmade", calibration)
    _outputs(run.root, run.out_dir)
    build_report(run)
    return run


def chromium_check(report: Path, screenshot: Path | None = None) -> dict:
    """Open ``report`` in headless Chromium; count images that loaded and broken links.

    A small page beside the report loads it in an iframe and, once loaded, checks every
    ``img`` (``complete`` and ``naturalWidth > 0``) and every link (anchors must exist in
    the page, files must load); Chromium's ``--dump-dom`` prints the verdict.
    """
    if not Path(CHROMIUM).is_file():
        pytest.skip("chromium is not installed (the test set-up installs Debian's chromium)")
    check = report.parent / f".check-{report.stem}.html"
    check.write_text(CHECK_PAGE.replace("REPORT", report.name), encoding="utf-8")
    base = [
        CHROMIUM,
        "--headless",
        "--no-sandbox",
        "--disable-gpu",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--allow-file-access-from-files",
    ]
    profile = report.parent / ".chromium-profile"
    env = {**os.environ, "HOME": str(profile)}
    try:
        out = subprocess.run(
            [
                *base,
                f"--user-data-dir={profile}",
                "--virtual-time-budget=15000",
                "--dump-dom",
                check.as_uri(),
            ],
            capture_output=True,
            text=True,
            timeout=120,
            env=env,
            check=True,
        ).stdout
        if screenshot is not None:
            screenshot.parent.mkdir(parents=True, exist_ok=True)
            subprocess.run(
                [
                    *base,
                    f"--user-data-dir={profile}",
                    "--window-size=1280,1600",
                    f"--screenshot={screenshot}",
                    report.as_uri(),
                ],
                capture_output=True,
                timeout=120,
                env=env,
                check=True,
            )
    finally:
        check.unlink(missing_ok=True)
        shutil.rmtree(profile, ignore_errors=True)
    start = out.find('<pre id="result">')
    assert start >= 0, f"the check page did not finish: {out[-500:]}"
    return json.loads(out[start + len('<pre id="result">') : out.index("</pre>", start)])


CHECK_PAGE = """<!DOCTYPE html><html><head><meta charset="utf-8"></head><body>
<iframe id="f" src="REPORT" style="width:1200px;height:900px"></iframe>
<script>
function exists(url) {
  return new Promise(function (resolve) {
    var x = new XMLHttpRequest();
    x.onload = function () { resolve(true); };
    x.onerror = function () { resolve(false); };
    try { x.open("GET", url); x.send(); } catch (e) { resolve(false); }
  });
}
document.getElementById("f").onload = async function () {
  var d = this.contentDocument;
  var imgs = Array.from(d.images);
  var bad = imgs.filter(function (i) { return !(i.complete && i.naturalWidth > 0); })
                .map(function (i) { return i.getAttribute("alt") || i.src.slice(0, 60); });
  var links = Array.from(d.querySelectorAll("a[href]"));
  var broken = [];
  for (const a of links) {
    var h = a.getAttribute("href");
    if (h.startsWith("#")) { if (!d.getElementById(h.slice(1))) broken.push(h); }
    else if (!(await exists(new URL(h, d.baseURI).href))) broken.push(h);
  }
  var pre = document.createElement("pre");
  pre.id = "result";
  pre.textContent = JSON.stringify({images: imgs.length, bad_images: bad,
                                    links: links.length, broken: broken,
                                    sections: d.querySelectorAll("section").length});
  document.body.appendChild(pre);
};
</script></body></html>
"""


@dataclass(frozen=True)
class DemoRun:
    """One ``hybridnav demo OUT`` run, shared by the demo tests."""

    out: Path
    stdout: str
    wall_s: float
    cpu_s: float
    """User + system CPU time of the demo and every process it waited for."""


@pytest.fixture(scope="session")
def demo_run(tmp_path_factory: pytest.TempPathFactory) -> DemoRun:
    """Run the installed ``hybridnav demo`` once per session, as a user would."""
    import resource
    import sys
    import time

    def children_cpu_s() -> float:
        r = resource.getrusage(resource.RUSAGE_CHILDREN)
        return r.ru_utime + r.ru_stime

    exe = Path(sys.executable).parent / "hybridnav"
    out = tmp_path_factory.mktemp("demo") / "demo-out"
    cpu0, t0 = children_cpu_s(), time.perf_counter()
    proc = subprocess.run(
        [str(exe), "demo", str(out)],
        capture_output=True,
        text=True,
        timeout=900,
        env={**os.environ, "COLUMNS": "120", "RERUN_ANALYTICS": "0"},
        check=False,
    )
    wall, cpu = time.perf_counter() - t0, children_cpu_s() - cpu0
    assert proc.returncode == 0, proc.stderr[-3000:]
    return DemoRun(out, proc.stdout, wall, cpu)

"""Feature-track quality against the truth: what the camera factors are given.

Usage: ``.venv/bin/python -m hybridnav.benchmarks.bench_tracks [--sessions DIR] [--dataset PATH]``

The fuse stage's ``FeatureTracker`` runs over a simulated session's keyframe images (one
per ``keyframe_interval_s``) with KLT started where each track's point projects at the
true pose, in two ways:

* each point at its own true depth (ray-cast on ``world.ply`` from its first view): the
  tracker alone;
* every point at one depth, the median of the tracked points' (as the stage predicts a
  camera-only track, with the median range of the laser line).

Each track is cut into chunks of ``max_track_views`` views, as a smart factor holds;
chunks with fewer than ``min_track_views`` views or under ``min_smart_baseline_m`` of
camera baseline are left out, as the stage does.  Each chunk's point is triangulated
with the true poses (GTSAM's ``triangulatePoint3``), and every view is compared with its
projection.  The figures are what the camera factors are given, their noise and their
outliers; docs/decisions/017-* (camera bearings at 7 px) quotes them (that σ is set by
the 19 sessions, not by these).
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gtsam
import numpy as np
import open3d as o3d
from hybridnav.benchmarks.bench_fuse import _demo_like_session
from hybridnav.benchmarks.results import write_result
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.native import open_native
from hybridnav.datasets.simulate.raycast import cast
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.tracks import FeatureTracker
from rich.console import Console
from rich.table import Table

OUTLIER_PX = (1.0, 3.0, 10.0)


def _world(root: Path) -> o3d.t.geometry.RaycastingScene:
    mesh = o3d.t.io.read_triangle_mesh(str(root / "groundtruth" / "world.ply"))
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        mesh.vertex.positions.to(o3d.core.float32), mesh.triangle.indices.to(o3d.core.uint32)
    )
    return scene


def track(
    ds: Dataset, scene: o3d.t.geometry.RaycastingScene, own_depth: bool, config: FuseConfig
) -> tuple[np.ndarray, list[list[tuple[int, np.ndarray]]]]:
    """The true camera poses ``T_W_C`` of the keyframes and every track's views
    ``(keyframe, pixel)``, KLT started from the true motion (``scene``: ``world.ply``)."""
    camera = ds.cameras["cam0"]
    K, K_inv, T_B_C = camera.K, np.linalg.inv(camera.K), np.asarray(camera.T_BS)
    stride = max(1, round(config.keyframe_interval_s * camera.rate_hz))
    frames = list(ds.frames("cam0"))[::stride]
    T_W_C = ds.ground_truth.states.poses_at(np.array([f.t_ns for f in frames])) @ T_B_C
    tracker = FeatureTracker(camera, config.frontend)
    points: dict[int, np.ndarray] = {}
    views: dict[int, list] = {}
    for i, frame in enumerate(frames):
        initial = None
        if tracker.tracks:
            prev, now = T_W_C[i - 1], np.linalg.inv(T_W_C[i])
            uv = np.array([t.uv for t in tracker.tracks])
            rays = np.column_stack([uv, np.ones(len(uv))]) @ K_inv.T @ prev[:3, :3].T
            rays /= np.linalg.norm(rays, axis=1, keepdims=True)
            new = [j for j, t in enumerate(tracker.tracks) if t.track_id not in points]
            if new:
                hits = cast(scene, prev[:3, 3][None], rays[new])
                reach = np.where(hits.hit, hits.t_hit, 30.0)
                for j, d in zip(new, reach, strict=True):
                    points[tracker.tracks[j].track_id] = prev[:3, 3] + d * rays[j]
            p_W = np.array([points[t.track_id] for t in tracker.tracks])
            if not own_depth:
                depth = np.median((p_W - prev[:3, 3]) @ prev[:3, 2])
                p_W = prev[:3, 3] + rays * (depth / (rays @ prev[:3, 2]))[:, None]
            p_C = p_W @ now[:3, :3].T + now[:3, 3]
            initial = uv.copy()
            front = p_C[:, 2] > 0.1
            initial[front] = (p_C[front] / p_C[front, 2:]) @ K[:2].T
        seen, _ = tracker.step(frame.image(), initial, None)
        for t in seen:
            views.setdefault(t.track_id, []).append((i, t.uv.copy()))
    return T_W_C, list(views.values())


def residuals(
    T_W_C: np.ndarray, tracks: list[list[tuple[int, np.ndarray]]], config: FuseConfig, K: np.ndarray
) -> dict[str, float | int]:
    """Per-view residuals of the smart-factor-sized chunks against their triangulated points."""
    f = config.frontend
    cal = gtsam.Cal3_S2(K[0, 0], K[1, 1], 0.0, K[0, 2], K[1, 2])
    per_view, worst, failed = [], [], 0
    for views in tracks:
        for start in range(0, len(views), f.max_track_views):
            chunk = views[start : start + f.max_track_views]
            centres = T_W_C[[k for k, _ in chunk], :3, 3]
            span = np.linalg.norm(centres.max(axis=0) - centres.min(axis=0))
            if len(chunk) < f.min_track_views or span < f.min_smart_baseline_m:
                continue
            poses = [gtsam.Pose3(T_W_C[k]) for k, _ in chunk]
            try:
                p = gtsam.triangulatePoint3(poses, cal, [uv for _, uv in chunk], 1e-9, True)
            except RuntimeError:
                failed += 1
                continue
            r = np.array(
                [
                    uv - gtsam.PinholeCameraCal3_S2(pose, cal).project(p)
                    for pose, (_, uv) in zip(poses, chunk, strict=True)
                ]
            )
            per_view.append(r)
            worst.append(np.abs(r).max())
    r, worst = np.concatenate(per_view), np.array(worst)
    return {
        "chunks": len(worst),
        "not triangulated": failed,
        "MAD sigma px": 1.4826 * float(np.median(np.abs(r))),
        "RMS px": float(np.sqrt(np.mean(r**2))),
        **{f"chunks > {t:g} px": 100 * float(np.mean(worst > t)) for t in OUTLIER_PX},
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--sessions", type=Path, default=Path("/tmp/hybridnav_bench_fuse"))
    parser.add_argument("--dataset", type=Path, help="a native session with world.ply")
    args = parser.parse_args()
    root = args.dataset or _demo_like_session(args.sessions, "urban", 1)
    ds, config, scene = open_native(root), FuseConfig(), _world(root)
    table = Table(title=f"feature tracks against the truth: {root.name}")
    rows = {}
    for label, own in (("each point's own depth", True), ("one depth for all", False)):
        T_W_C, tracks = track(ds, scene, own, config)
        rows[label] = residuals(T_W_C, tracks, config, ds.cameras["cam0"].K)
    table.add_column("KLT started from the true motion and")
    for key in next(iter(rows.values())):
        table.add_column(key + (" %" if key.startswith("chunks >") else ""), justify="right")
    for label, row in rows.items():
        cells = (f"{v:.2f}" if isinstance(v, float) else str(v) for v in row.values())
        table.add_row(label, *cells)
    Console(width=200).print(table)
    config = {"dataset": root.name, "outlier_px": OUTLIER_PX}
    print(f"result: {write_result('bench_tracks', rows, config)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())

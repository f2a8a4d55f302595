"""Cost and fidelity of the calibration-session simulator.

Usage: ``python -m hybridnav.benchmarks.bench_simulate_calibration [--views 20] [--cores 1]``

In one run:

* renders a ``--views`` session of the default stand (1024x768, 4x4 sub-samples
  at edges, 9-ray laser footprint, 10 scans per view), pinned to ``--cores``
  CPU cores, and prints wall and CPU time: session total, per view, per image
  (the stand region and its anti-aliasing, over the background rendered once),
  per laser view, the one-off background render, and writing the dataset;
* re-applies noise with a new seed and re-writes the dataset (what a Monte
  Carlo run over noise costs, without re-rendering);
* measures every ring of every valid view in the clean (noise-free) images with the
  estimator of ``tests/simulate/test_calibration_image.py`` (sub-pixel edges,
  two fitted ellipses, concentric-circle centre) and prints the error of the
  rendered ring centres against the true projection, and, beside it, the
  perspective shift that a naive "centre of the outer ellipse" would suffer;
* prints how far paper eq. (2) is from the true pB3 on the two-plane stand
  when fed the laser's 3-D p34 (p4 on the back plate): the planar model's error;
* counts the valid views in which the laser sees between the plates past p3.
"""

from __future__ import annotations

import argparse
import importlib.util
import math
import os
import tempfile
import time
from pathlib import Path

import cv2
import numpy as np
from hybridnav.benchmarks.results import write_result
from hybridnav.datasets.simulate import calibration as sim
from hybridnav.datasets.simulate import rig
from hybridnav.datasets.simulate.calibration_config import CalibrationSimConfig
from hybridnav.datasets.simulate.calibration_writer import write_session
from hybridnav.datasets.simulate.stand_laser import clean_ranges
from hybridnav.datasets.simulate.view_render import StandViewRenderer

REPO = Path(__file__).resolve().parents[1]


class Clock:
    """Wall and CPU seconds of a block."""

    def __enter__(self) -> Clock:
        self.w, self.c = time.perf_counter(), time.process_time()
        return self

    def __exit__(self, *exc: object) -> None:
        self.wall = time.perf_counter() - self.w
        self.cpu = time.process_time() - self.c


def _ring_estimator():
    path = REPO / "tests" / "simulate" / "test_calibration_image.py"
    spec = importlib.util.spec_from_file_location("ring_estimator", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def timing(views: int) -> tuple[sim.CleanSession, dict[str, float]]:
    """Render and write a session of ``views`` views; the session and its costs (s)."""
    config = CalibrationSimConfig(views=views, seed=1)
    with Clock() as total:
        session = sim.render_session(config)
    camera, laser = session.camera, session.laser
    with Clock() as bg:
        renderer = StandViewRenderer(session.background, camera, config.supersample)
    img_w = img_c = las_w = las_c = 0.0
    for view in session.views:
        model = sim.scene_for(config.stand, session.background, view.T_C_O)
        stand = model.surfaces[len(session.background.surfaces) :]
        with Clock() as c:
            renderer.render(stand, model)
        img_w, img_c = img_w + c.wall, img_c + c.cpu
        with Clock() as c:
            clean_ranges(model, laser, session.T_C_L, rig.LASER_DIVERGENCE_RAD, 9)
        las_w, las_c = las_w + c.wall, las_c + c.cpu
    with tempfile.TemporaryDirectory() as tmp, Clock() as wr:
        write_session(session, Path(tmp) / "ds")
    with tempfile.TemporaryDirectory() as tmp, Clock() as rn:
        write_session(session, Path(tmp) / "ds", noise_seed=12345)
    n = len(session.views)
    print(f"session of {n} views (render_session): wall {total.wall:.2f} s, cpu {total.cpu:.2f} s")
    print(f"  per view: wall {total.wall / n:.3f} s, cpu {total.cpu / n:.3f} s")
    print(f"  background, once per session: wall {bg.wall:.3f} s, cpu {bg.cpu:.3f} s")
    print(f"  per image (stand region): wall {img_w / n:.3f} s, cpu {img_c / n:.3f} s")
    print(f"  per laser view (1081 beams x 9 rays): wall {las_w / n:.4f} s, cpu {las_c / n:.4f} s")
    print(f"write_session (noise + PNG + npy): wall {wr.wall:.2f} s, cpu {wr.cpu:.2f} s")
    print(f"re-noise with a new seed and re-write: wall {rn.wall:.2f} s, cpu {rn.cpu:.2f} s")
    return session, {
        "views": n,
        "render_wall_s": total.wall,
        "render_cpu_s": total.cpu,
        "background_cpu_s": bg.cpu,
        "image_cpu_s_per_view": img_c / n,
        "laser_cpu_s_per_view": las_c / n,
        "write_cpu_s": wr.cpu,
        "renoise_write_cpu_s": rn.cpu,
    }


def ring_accuracy(session: sim.CleanSession) -> dict[str, float]:
    est = _ring_estimator()
    stand, cam = session.config.stand, session.camera
    errors, shifts = [], []
    for view in session.views:
        if not view.truth.valid:
            continue
        clean = np.clip(np.rint(view.image() * 255.0), 0, 255).astype(np.uint8)
        gray = cv2.cvtColor(clean, cv2.COLOR_BGR2GRAY).astype(float)
        for centre_O in stand.ring_centres_O():
            true_px, centre, _, _, _ = est.measure_ring(
                gray, cam.K, cam.dist, view.T_C_O, centre_O, stand
            )
            errors.append(float(np.linalg.norm(centre - true_px)))
            H = est.plane_homography(cam.K, view.T_C_O, centre_O)
            c_out = est.conic_centre(est.circle_image_conic(H, stand.r_out))
            shifts.append(float(np.linalg.norm(c_out - true_px)))
    e, s = np.array(errors), np.array(shifts)
    print(f"ring centres, {e.size} rings of noise-free valid views (px):")
    print(f"  rendered vs true projection: median {np.median(e):.3f}, 95% "
          f"{np.percentile(e, 95):.3f}, max {e.max():.3f}")  # fmt: skip
    print(f"  perspective shift of the outer ellipse's centre: median {np.median(s):.3f}, "
          f"max {s.max():.3f}")  # fmt: skip
    return {
        "rings": int(e.size),
        "centre_error_px_median": float(np.median(e)),
        "centre_error_px_p95": float(np.percentile(e, 95)),
        "centre_error_px_max": float(e.max()),
        "outer_ellipse_shift_px_median": float(np.median(s)),
        "outer_ellipse_shift_px_max": float(s.max()),
    }


def planar_model_error(session: sim.CleanSession) -> dict[str, float]:
    _p_L, _p_O, dist = sim.feature_rows(session)
    ok = np.all(np.isfinite(dist), axis=1)
    b = session.config.stand.b
    eq2 = dist[ok, 0] * math.sqrt(2.0) * b / (dist[ok, 0] + dist[ok, 1])
    err = (eq2 - dist[ok, 2]) * 1e3
    print(f"paper eq. (2) with the laser's 3-D p34 on morozov2024, {ok.sum()} views: "
          f"pB3 error mean {err.mean():+.1f} mm, max |{np.abs(err).max():.1f}| mm")  # fmt: skip
    return {"views": int(ok.sum()), "pB3_error_mm_mean": float(err.mean()),
            "pB3_error_mm_max_abs": float(np.abs(err).max())}  # fmt: skip


def plate_gaps(session: sim.CleanSession) -> dict[str, int]:
    valid = [v for v in session.views if v.truth.valid]
    gaps = sum(bool(v.truth.gap) for v in valid)
    print(f"valid views where the laser sees between the plates past p3: {gaps} of {len(valid)}")
    return {"valid_views": len(valid), "gap_views": gaps}


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--views", type=int, default=20)
    parser.add_argument("--cores", type=int, default=1, help="CPU cores to pin the run to")
    args = parser.parse_args()
    cores = sorted(os.sched_getaffinity(0))[: args.cores]
    os.sched_setaffinity(0, cores)
    print(f"pinned to cores {cores}; load average {os.getloadavg()[0]:.1f}")
    session, cost = timing(args.views)
    figures = {
        "cost": cost,
        "ring_centres": ring_accuracy(session),
        "paper_eq2_with_3d_p34": planar_model_error(session),
        "plate_gaps": plate_gaps(session),
    }
    config = {"views": args.views, "cores": args.cores, "seed": 1}
    print(f"result: {write_result('bench_simulate_calibration', figures, config)}")


if __name__ == "__main__":
    main()

"""Write a simulated calibration session as a native dataset (SPEC section 4), all or nothing.

Files beyond those every calibration session has (``cam0``, ``scan0``,
``groundtruth/calibration.yaml``, ``stand_poses.csv``, ``features.csv``):

* ``groundtruth/views.csv`` — ``#timestamp [ns],valid,kind,gap,reason`` per
  view: whether the view obeys the paper's valid-view rule, how an invalid one
  was made (``ring_out``, ``laser_above``, ``laser_below``, ``laser_partial``,
  ``corners_out``), whether the laser sees the background through a gap
  between the plates just past p3 (``morozov2024``; empty when p3 is not seen
  or for other stands) and what exactly the view violates;
* ``groundtruth/world.ply`` — the static background (room and clutter) in
  the camera frame, so laser ranges can be checked against it.
"""

from __future__ import annotations

import csv
import io
from collections.abc import Callable
from pathlib import Path

import numpy as np
import open3d as o3d
from hybridnav.datasets.atomic import atomic_dir, write_text
from hybridnav.datasets.groundtruth import FeaturePoints, StandPoses
from hybridnav.datasets.layout import DatasetInfo
from hybridnav.datasets.native_writer import NativeWriter
from hybridnav.datasets.progress import Progress, no_progress
from hybridnav.datasets.simulate.calibration import (
    CalibrationSimConfig,
    CleanSession,
    NoiseModel,
    feature_rows,
    noisy_views,
    render_session,
)
from hybridnav.datasets.simulate.clutter import background_mesh

VIEWS_CSV = "views.csv"
VIEWS_HEADER = ("#timestamp [ns]", "valid", "kind", "gap", "reason")


def _notes(session: CleanSession, noise: NoiseModel, noise_seed: int) -> dict[str, object]:
    cfg = session.config
    n_invalid = sum(not v.truth.valid for v in session.views)
    notes: dict[str, object] = {
        "simulator": "hybridnav simulate calibration",
        "seed": cfg.seed,
        "noise_seed": noise_seed,
        "views": len(session.views),
        "invalid_views": n_invalid,
        "scans_per_view": cfg.scans_per_view,
        "noise": noise.model_dump(),
        "supersample": cfg.supersample,
        "beam_subrays": cfg.beam_subrays,
        "frames": "body = world = cam0 (T_BS identity); scan0 T_BS is the nominal mounting, "
        "the true T_CL is in groundtruth/calibration.yaml",
    }
    if not cfg.laser.is_default:  # the original laser's sessions stay byte-identical
        notes["laser_model"] = cfg.laser.model_dump()
    return notes


def views_csv_text(session: CleanSession) -> str:
    """The ``groundtruth/views.csv`` text."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(VIEWS_HEADER)
    for v in session.views:
        gap = "" if v.truth.gap is None else int(v.truth.gap)
        writer.writerow([v.t_ns, int(v.truth.valid), v.kind, gap, v.truth.reason])
    return buf.getvalue()


def write_session(
    session: CleanSession,
    out: Path | str,
    noise_seed: int | None = None,
    noise: NoiseModel | None = None,
) -> Path:
    """Write the session with sensor noise from ``noise_seed`` (default: the config's seed).

    Re-rendering is not needed to draw new noise: call this again on the same
    session with another ``noise_seed`` (or another ``noise`` model).
    """
    out = Path(out)
    noise = noise or session.config.noise
    seed = session.config.seed if noise_seed is None else noise_seed
    laser = session.laser.model_copy(update={"range_sigma": noise.range_sigma})
    info = DatasetInfo(
        name=out.name,
        kind="calibration",
        stand=session.config.stand,
        notes=_notes(session, noise, seed),
    )
    with atomic_dir(out) as tmp, NativeWriter(tmp, info) as writer:
        cam = writer.camera("cam0", session.camera)
        scan = writer.laser("scan0", laser)
        for view, noisy in zip(session.views, noisy_views(session, seed, noise), strict=True):
            assert noisy.image is not None  # noisy_views makes images by default
            cam.write(view.t_ns, noisy.image)
            for t_ns, ranges in zip(session.scan_times_ns(view), noisy.scans, strict=True):
                scan.write(t_ns, ranges)
        gt = writer.ground_truth()
        gt.write_calibration(session.T_C_L)
        t_ns = np.array([v.t_ns for v in session.views], dtype=np.int64)
        gt.write_stand_poses(StandPoses(t_ns, np.stack([v.T_C_O for v in session.views])))
        p_L, p_O, dist = feature_rows(session)
        gt.write_features(FeaturePoints(t_ns, p_L, p_O, dist[:, 0], dist[:, 1], dist[:, 2]))
        write_text(gt.folder / VIEWS_CSV, views_csv_text(session))
        o3d.io.write_triangle_mesh(str(gt.world_ply_path()), background_mesh(session.background))
    return out


def simulate_calibration(
    config: CalibrationSimConfig,
    out: Path | str,
    progress: Callable[[int, str], Progress] = no_progress,
) -> Path:
    """Render and write a calibration session: the one call behind ``hybridnav simulate
    calibration``.  Same config (seed included) -> byte-identical dataset."""
    return write_session(render_session(config, progress), out)

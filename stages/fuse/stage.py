"""The fuse stage: a navigation dataset (and a calibration) in, trajectories and metrics out.

``run`` gathers the estimator's inputs from the dataset — the IMU stream and
its noise model, gravity, GNSS fixes when the dataset has them, the camera
and the first laser with their extrinsics — runs the estimator with the
hybrid front end, and writes the outputs of docs/interfaces.md into the stage's
work folder.  ``T_C_L`` comes from ``--calibration`` (``T_B_L = T_B_C · T_C_L``);
without one, scan0's ``T_BS`` is used (for a simulated session: the
drawing's nominal mounting, not the truth) and a note says so.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from hybridnav.datasets.calibration_file import read_calibration
from hybridnav.datasets.dataset import Dataset, ImuArrays
from hybridnav.datasets.errors import ConfigError, FusionError
from hybridnav.datasets.geometry import invert_T
from hybridnav.datasets.groundtruth import StateTrajectory
from hybridnav.datasets.placement import place_laser
from hybridnav.stages.contract import Stage, StageContext, degraded_note
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.diagnostics import scan_time_offset
from hybridnav.stages.fuse.dynamic_init import EarlyScans
from hybridnav.stages.fuse.estimator import fuse
from hybridnav.stages.fuse.evaluate import evaluate_outputs, scan_match_residuals
from hybridnav.stages.fuse.frontend import SensorFrontend, SensorRig
from hybridnav.stages.fuse.imu import ImuTimeline, preintegration_params
from hybridnav.stages.fuse.interface import FusionInputs, FusionResult, TrajectorySinks
from hybridnav.stages.fuse.metrics import gnss_metrics
from hybridnav.stages.fuse.outputs import TumWriter, write_covariances, write_json, write_tum
from hybridnav.stages.fuse.start_metrics import initial_state_metrics
from hybridnav.stages.fuse.trust import TrustVerdict, assess

GT_CHUNK = 20_000
"""Truth rows converted and written at a time."""
OFFSET_WARNING_S = 0.02
"""A laser clock offset estimate beyond this is reported as a problem."""

OUTPUTS = (
    "trajectory_fused.tum",
    "trajectory_fused_dense.tum",
    "trajectory_imu_only.tum",
    "trajectory_fused_cov.csv",
    "fuse_metrics.json",
)


def sensor_rig(ds: Dataset, calibration: Path | None, ground: str | None = None) -> SensorRig:
    """The camera and laser the front end uses, with ``T_B_L`` and ``T_C_L`` and notes.

    The pair is the one the calibration file names (``camera``/``laser`` keys, cam0 and
    scan0 without them) when the dataset has it, else the first camera and laser: the
    map and the recording place the laser by the same rule.  The ground laser is
    ``ground`` if named, else the first other laser with a ``T_BS``.
    """
    notes: list[str] = []
    calib = read_calibration(calibration) if calibration is not None else None
    cam_name = next(iter(ds.cameras), None)
    laser_name = next(iter(ds.lasers), None)
    if calib is not None and calib.camera in ds.cameras and calib.laser in ds.lasers:
        cam_name, laser_name = calib.camera, calib.laser
    camera = ds.cameras.get(cam_name) if cam_name else None
    laser = ds.lasers.get(laser_name) if laser_name else None
    T_B_L = None
    T_C_L = None
    if laser is not None and laser_name is not None:
        placement = place_laser(ds, laser_name, calib)
        T_B_L = placement.T_B_L
        if camera is not None and T_B_L is not None:
            if placement.calibrated and calib is not None:
                T_C_L = calib.T_C_L
                notes.append(f"T_CL from {calibration}")
            else:
                T_C_L = invert_T(np.asarray(camera.T_BS)) @ T_B_L
                notes.append(f"no --calibration: T_CL from {laser_name}/sensor.yaml T_BS (nominal)")
    if calibration is not None and (camera is None or laser is None):
        notes.append("--calibration ignored: the dataset has no camera–laser pair")
    if laser is not None and T_B_L is None:
        notes.append(f"{laser_name} has no T_BS and no calibration was given: laser unused")
    if camera is None:
        notes.append("no camera: hybrid and bearing factors unavailable")
    if laser is None:
        notes.append("no laser: hybrid and scan-matching factors unavailable")
    ground_name, T_B_G = _ground_laser(ds, ground, laser_name, T_B_L, notes)
    return SensorRig(cam_name, camera, laser_name, laser, T_B_L, T_C_L, ground_name, T_B_G, notes)


def _ground_laser(
    ds: Dataset,
    name: str | None,
    front_end: str | None,
    T_B_L: np.ndarray | None,
    notes: list[str],
) -> tuple[str | None, np.ndarray | None]:
    """The laser that looks at the ground, and its placement (the front end's own if it is
    the same laser: calibrated)."""
    if name is None:
        others = (n for n, s in ds.lasers.items() if n != front_end and s.T_BS is not None)
        name = next(others, None)
        if name is None:
            notes.append("no second laser with a T_BS: ground factors unavailable")
            return None, None
    elif name not in ds.lasers:
        has = ", ".join(ds.lasers)
        problem = f"no laser {name} in {ds.root} (has {has})"
        raise ConfigError("config", problem, "fuse.ground.laser")
    T = T_B_L if name == front_end else ds.lasers[name].T_BS
    if T is None:
        notes.append(f"{name} has no T_BS: ground factors unavailable")
        return None, None
    notes.append(f"ground seen by {name}")
    return name, np.asarray(T)


READ_MARGIN_S = 5.0
"""With ``max_duration_s``, data this far past the end is still read (the last keyframe's
scan, the dense trajectory's last samples)."""


def _imu_arrays(ds: Dataset, name: str, max_duration_s: float | None) -> ImuArrays:
    """The IMU stream as arrays; only its first ``max_duration_s`` (plus a margin) if set."""
    if max_duration_s is None:
        return ds.imu_arrays(name)
    t, g, a = [], [], []
    for sample in ds.imu_samples(name):
        if t and (sample.t_ns - t[0]) * 1e-9 > max_duration_s + READ_MARGIN_S:
            break
        t.append(sample.t_ns)
        g.append(sample.gyro)
        a.append(sample.accel)
    return ImuArrays(
        np.asarray(t, dtype=np.int64), np.asarray(g).reshape(-1, 3), np.asarray(a).reshape(-1, 3)
    )


def _truth(ds: Dataset, imu: ImuArrays, max_duration_s: float | None) -> StateTrajectory | None:
    """The ground truth over the fused span: with ``max_duration_s``, only the part up to
    the end of the IMU data read, so that a short prefix of a long session costs what a
    short session costs (the truth is written and interpolated)."""
    truth = ds.ground_truth.states if ds.ground_truth is not None else None
    if truth is None or max_duration_s is None:
        return truth
    return truth.until(int(imu.t_ns[-1]))


def _early_scans(
    ds: Dataset, rig: SensorRig, t_start_ns: int, config: FuseConfig
) -> EarlyScans | None:
    """The front-end laser's scans over the first seconds (the initialisation in motion
    reads them before the front end starts)."""
    if rig.laser_name is None or rig.T_B_L is None:
        return None
    init = config.init
    span = max(init.dynamic_window_s, init.static_search_s + init.window_s)
    horizon = t_start_ns + round((span + READ_MARGIN_S) * 1e9)
    scans = []
    for scan in ds.scans(rig.laser_name):
        if scan.t_ns > horizon:
            break
        scans.append(scan)
    return EarlyScans(tuple(scans), np.asarray(rig.T_B_L))


def _inputs(
    ds: Dataset, config: FuseConfig, rig: SensorRig
) -> tuple[FusionInputs, StateTrajectory | None]:
    imu_name = next(iter(ds.imus), None)
    if imu_name is None:
        raise FusionError(f"{ds.root}: no IMU in the dataset (the graph is built on one)")
    imu = _imu_arrays(ds, imu_name, config.max_duration_s)
    if imu.t_ns.size < 2:
        raise FusionError(f"{ds.root / imu_name}: fewer than two IMU samples")
    gnss = ds.gnss
    truth = _truth(ds, imu, config.max_duration_s)
    frame = config.init.world_frame
    gauge = None
    if truth is not None and len(truth) > 1 and frame in ("auto", "groundtruth"):
        gauge = truth.poses_at
    early = _early_scans(ds, rig, int(imu.t_ns[0]), config)
    return FusionInputs(imu, ds.imus[imu_name], ds.info.gravity, gnss, gauge, early), truth


def _metrics(
    ds: Dataset,
    config: FuseConfig,
    inputs: FusionInputs,
    result: FusionResult,
    frontend: SensorFrontend,
    out: Path,
    truth: StateTrajectory | None,
    verdict: TrustVerdict,
) -> dict:
    """``fuse_metrics.json``: factor counts, diagnostics, and the accuracy of the files in
    ``out`` when the dataset has a truth (``evaluate.evaluate_outputs``)."""
    counts = result.counts
    odometry = frontend.odometry
    used = [k for k, n in counts["added"].items() if n > 0]
    m: dict = {
        "keyframes": int(result.keyframe_t_ns.size),
        "duration_s": float((result.keyframe_t_ns[-1] - result.keyframe_t_ns[0]) * 1e-9),
        "factor_types_used": used,
        "factors": counts["added"],
        "skipped": counts["skipped"],
        "skip_reasons": counts["skip_reasons"],
        "degraded": counts["degraded"],
        "frontend": dict(frontend.counts),
        "reader_skips": {name: len(ds.skips_of(name)) for name in ds.sensors},
        "scan_matching": scan_match_residuals(
            odometry.matches if odometry is not None else [],
            result.poses,
            frontend.rig.T_B_L if frontend.rig.T_B_L is not None else np.eye(4),
        ),
        "solver": {"method": config.solver.method, "factorization": result.factorization},
        "solver_comparison": result.solver_comparison,
        "initial_state": initial_state_metrics(
            result.init, result.poses[0], result.velocities[0], truth
        ),
        "trust": verdict.as_dict(),
        "notes": list(result.notes),
    }
    degenerate = m["scan_matching"].get("degenerate_matches", 0)
    if degenerate:
        dropped = m["scan_matching"]["dropped_directions"]
        m["notes"].append(
            f"{degenerate} of {m['scan_matching']['matches']} scan matches degenerate (the "
            f"scan cannot see {dropped['translation']} translation and {dropped['yaw']} yaw "
            "directions, e.g. along a tunnel): no information along them"
        )
    if odometry is not None:
        offset = scan_time_offset(
            odometry.matches + odometry.refused,
            result.keyframe_t_ns,
            result.dense_t_ns,
            result.dense_poses,
            frontend.rig.T_B_L,
        )
        m["scan_time_offset_estimate_s"] = offset
        if offset is not None and abs(offset) > OFFSET_WARNING_S and not verdict.trajectory_trusted:
            m["notes"].append(
                "no laser clock diagnostic: the trajectory it would be measured against "
                "disagrees with the IMU"
            )
        elif offset is not None and abs(offset) > OFFSET_WARNING_S:
            m["notes"].append(
                f"scan timestamps look {offset * 1e3:+.0f} ms off the IMU clock (the scan "
                "matches fit the trajectory best when shifted so): hybrid ranges suspect"
            )
    if frontend.visual is not None:
        per_kf = np.asarray(frontend.visual.hybrid_per_keyframe)
        m["hybrid_per_keyframe"] = {
            "mean": float(per_kf.mean()) if per_kf.size else 0.0,
            "zero": int((per_kf == 0).sum()),
        }
    if inputs.gnss is not None and result.gnss_used is not None:
        m["gnss"] = gnss_metrics(
            result.dense_t_ns,
            result.dense_poses,
            inputs.gnss.t_ns,
            inputs.gnss.p_W,
            result.gnss_used,
            config.gnss.outages,
            int(result.keyframe_t_ns[0]),
        )
    shared = inputs.gauge is not None or bool(counts["added"]["gnss"])
    m["world_frame"] = "shared" if shared else "gauge"
    evaluation = evaluate_outputs(out, gauge=not shared)
    if evaluation is not None:
        m["evaluation"] = evaluation.summary()
    return m


def _trust(
    inputs: FusionInputs, config: FuseConfig, result: FusionResult, frontend: SensorFrontend
) -> TrustVerdict:
    """The checks of ``trust.py``; a diverged solution is a ``FusionError`` (exit code 4):
    nothing of it is usable, so nothing is installed."""
    timeline = ImuTimeline(inputs.imu)
    params = preintegration_params(inputs.imu_config, inputs.gravity, config.imu)
    matches = frontend.odometry.matches if frontend.odometry is not None else []
    verdict = assess(result, timeline, params, matches, frontend.rig.T_B_L, config.trust)
    if verdict.status == "failed":
        raise FusionError("; ".join(verdict.reasons))
    return verdict


def run(ctx: StageContext) -> None:
    """Fuse the dataset; write trajectories, covariances and ``fuse_metrics.json``."""
    config = ctx.config
    assert isinstance(config, FuseConfig)
    ds = ctx.dataset
    rig = sensor_rig(ds, ctx.calibration, config.ground.laser)
    inputs, truth = _inputs(ds, config, rig)
    frontend = SensorFrontend(ds, rig, config)
    out = ctx.work_dir
    with (
        TumWriter(out / "trajectory_fused_dense.tum") as dense,
        TumWriter(out / "trajectory_imu_only.tum") as imu_only,
    ):
        sinks = TrajectorySinks(dense.write, imu_only.write)
        result = fuse(inputs, config, frontend, ctx.progress, sinks)
    verdict = _trust(inputs, config, result, frontend)
    write_tum(out / "trajectory_fused.tum", result.keyframe_t_ns, result.poses)
    covs = result.covariances
    if covs is None:
        covs = np.full((result.keyframe_t_ns.size, 6, 6), np.nan)
        ctx.notes.append("marginal covariances not computed (solver.covariances false)")
    write_covariances(out / "trajectory_fused_cov.csv", result.keyframe_t_ns, covs)
    if truth is not None and len(truth):
        step = config.dense_decimation
        with TumWriter(out / "trajectory_gt.tum") as gt:
            for i in range(0, len(truth), GT_CHUNK * step):
                rows = slice(i, i + GT_CHUNK * step, step)
                gt.write(truth.t_ns[rows], truth.poses(rows))
    metrics = _metrics(ds, config, inputs, result, frontend, out, truth, verdict)
    write_json(out / "fuse_metrics.json", metrics)
    ctx.notes.extend(metrics["notes"])
    ctx.notes.extend(degraded_note(f"fuse: {reason}") for reason in verdict.reasons)
    skipped = {k: n for k, n in result.counts["skipped"].items() if n}
    if skipped:
        ctx.notes.append(f"factors skipped: {skipped}")


STAGE = Stage(
    name="fuse",
    kinds=("navigation",),
    needs=("ingest",),
    outputs=OUTPUTS,
    run=run,
    config_model=FuseConfig,
)

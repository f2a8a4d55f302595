"""The estimator: one pass over a session, keyframe by keyframe, then the final solve.

``fuse`` is the stage's core and also what the KITTI check and the benchmark
call directly.  The pass is incremental (iSAM2 or a fixed-lag smoother), so
that the front end always has a current estimate to predict from; a batch
Levenberg–Marquardt solve over the whole graph follows when asked, started
from the same initial guesses the incremental pass inserted.
"""

from __future__ import annotations

from collections.abc import Callable

import gtsam
import numpy as np
from gtsam.symbol_shorthand import B, V, X
from hybridnav.datasets.errors import FusionError
from hybridnav.datasets.progress import Progress, no_progress
from hybridnav.stages.fuse.config import FuseConfig
from hybridnav.stages.fuse.initialise import InitialState, initial_state
from hybridnav.stages.fuse.interface import (
    KEEP_DENSE_EVERY,
    Frontend,
    FusionInputs,
    FusionResult,
    TrajectorySinks,
)
from hybridnav.stages.fuse.keyframe_pass import KeyframePass
from hybridnav.stages.fuse.solver import (
    IncrementalSolver,
    batch_marginals,
    batch_solve,
    solve_error,
)
from hybridnav.stages.fuse.trajectories import dense_chunks, imu_only_chunks

ProgressFactory = Callable[[int, str], Progress]


def fuse(
    inputs: FusionInputs,
    config: FuseConfig,
    frontend: Frontend | None = None,
    progress: ProgressFactory = no_progress,
    sinks: TrajectorySinks | None = None,
) -> FusionResult:
    """Run the estimator over a session.

    ``sinks`` receive the IMU-rate dense and IMU-only trajectories as they are made.

    Raises:
        FusionError: the graph cannot be solved (names the keyframe and the likely cause),
            or the session is too short to hold two keyframes.
    """
    run = KeyframePass(inputs, config, frontend)
    try:
        return _run(run, inputs, config, frontend, progress, sinks)
    finally:
        if frontend is not None:
            frontend.close()


def _run(
    run: KeyframePass,
    inputs: FusionInputs,
    config: FuseConfig,
    frontend: Frontend | None,
    progress: ProgressFactory,
    sinks: TrajectorySinks | None,
) -> FusionResult:
    times, gnss_per_kf, mask, t0 = run.schedule()
    if times.size < 2:
        raise FusionError(
            f"session too short: {times.size} keyframe(s) after t = {t0 * 1e-9:.3f} s"
        )
    gnss_for_init = inputs.gnss.subset(mask) if mask is not None and inputs.gnss else None
    init = initial_state(
        run.timeline,
        run.params,
        int(times[0]),
        inputs.gravity,
        config.init,
        gnss_for_init,
        None if inputs.gauge is None else inputs.gauge(times[:1])[0],
        inputs.early_scans,
        config.scan_matching,
    )
    run.notes.extend(init.notes)
    run.factorization = config.solver.factorization
    run.solver = IncrementalSolver(config.solver, run.factorization)
    graph = run.graph
    graph.add_keyframe(
        int(times[0]),
        init.pose,
        init.velocity if run.use_imu else None,
        init.bias if run.use_imu else None,
    )
    graph.add_priors(init, run.use_imu)
    run.states[0] = (init.pose, init.velocity, init.bias)
    run.motion.reset(int(times[0]), init.pose, init.velocity, init.bias)
    if 0 in gnss_per_kf:
        run.add_gnss(0, gnss_per_kf[0])
    bar = progress(int(times.size), "fuse: keyframes")
    if frontend is not None:
        frontend.prepare(times, run.factorization)
        frontend.on_keyframe(0, int(times[0]), run.motion, graph, run.solver)
    run.update(0)
    bar.advance()
    for k in range(1, times.size):
        t = int(times[k])
        pose, vel, imu_factor = run.predict(k, t)
        bias = run.states[k - 1][2] if run.use_imu else None
        graph.add_keyframe(t, pose, vel, bias)
        if imu_factor is not None:
            graph.add("imu", imu_factor)
        if k in gnss_per_kf:
            run.add_gnss(k, gnss_per_kf[k])
        if frontend is not None:
            frontend.on_keyframe(k, t, run.motion, graph, run.solver)
        if run.update_due(k, times):
            run.update(k)
        else:
            run.states[k] = (
                pose,
                vel if vel is not None else np.zeros(3),
                bias if bias is not None else gtsam.imuBias.ConstantBias(),
            )
            run.motion.reset(t, pose, vel, bias)
        bar.advance()
    bar.close()
    return _finish(run, init, mask, sinks)


def _finish(
    run: KeyframePass, init: InitialState, mask: np.ndarray | None, sinks: TrajectorySinks | None
) -> FusionResult:
    """Final estimate (incremental, batch or both), covariances, dense and IMU-only tracks."""

    cfg = run.config
    n = run.graph.n_keyframes
    keys = [X(k) for k in range(n)]
    comparison = None
    if run.solver.fixed_lag:
        run.smooth_departed()
        states = [run.states[k] for k in range(n)]
        covs = [run.covariances.get(k) for k in range(n)] if cfg.solver.covariances else None
    else:
        try:
            run.solver.converge(cfg.solver.final_updates)
        except RuntimeError as exc:
            raise solve_error(exc, run.graph.keyframe_t_ns) from exc
        incremental = run.solver.estimate()
        states = _read_states(incremental, n, run.use_imu)
        covs = [run.solver.marginal(k) for k in keys] if cfg.solver.covariances else None
        if cfg.solver.method in ("batch", "both"):
            try:
                batch = batch_solve(
                    run.graph.full, run.graph.initial, cfg.solver, run.factorization
                )
                batch_covs = batch_marginals(run.graph.full, batch, keys) if covs else None
            except RuntimeError as exc:
                raise solve_error(exc, run.graph.keyframe_t_ns) from exc
            batch_states = _read_states(batch, n, run.use_imu)
            comparison = _compare(states, batch_states, run.graph.full, incremental, batch)
            states, covs = batch_states, list(batch_covs) if batch_covs is not None else None
    t_ns = np.asarray(run.graph.keyframe_t_ns, dtype=np.int64)
    poses = np.stack([s[0].matrix() for s in states])
    result = FusionResult(
        keyframe_t_ns=t_ns,
        poses=poses,
        velocities=np.stack([s[1] for s in states]),
        biases=np.stack([np.asarray(s[2].vector()) for s in states]),
        covariances=None if covs is None or any(c is None for c in covs) else np.stack(covs),
        init=init,
        counts=run.graph.counts(),
        notes=run.notes + (run.frontend.notes() if run.frontend is not None else []),
        gnss_used=mask,
        solver_comparison=comparison,
        factorization=run.factorization,
    )
    _trajectories(run, init, t_ns, states, result, sinks)
    return result


def _trajectories(
    run: KeyframePass,
    init: InitialState,
    t_ns: np.ndarray,
    states: list,
    result: FusionResult,
    sinks: TrajectorySinks | None,
) -> None:
    """Stream the IMU-rate tracks to the sinks; keep what the metrics need."""
    decimation = run.config.dense_decimation
    kept_t, kept_T = [], []
    for t, T in dense_chunks(run.timeline, run.params, t_ns, states, decimation):
        if sinks is not None:
            sinks.dense(t, T)
        keep = (np.arange(t.size) % KEEP_DENSE_EVERY == 0) | np.isin(t, t_ns)
        kept_t.append(t[keep])
        kept_T.append(T[keep])
    result.dense_t_ns, result.dense_poses = np.concatenate(kept_t), np.concatenate(kept_T)
    poses = []
    for t, T in imu_only_chunks(run.timeline, run.params, init, t_ns, decimation):
        if sinks is not None:
            sinks.imu_only(t, T)
        poses.append(T[-1])  # every chunk ends on the next keyframe
    result.imu_only_poses = np.stack(poses)


def _read_states(values: gtsam.Values, n: int, with_imu: bool) -> list:
    out = []
    for k in range(n):
        vel = values.atVector(V(k)) if with_imu else np.zeros(3)
        bias = values.atConstantBias(B(k)) if with_imu else gtsam.imuBias.ConstantBias()
        out.append((values.atPose3(X(k)), vel, bias))
    return out


def _compare(
    incremental: list,
    batch: list,
    graph: gtsam.NonlinearFactorGraph,
    v_inc: gtsam.Values,
    v_batch: gtsam.Values,
) -> dict:
    """How far the incremental answer is from the batch one (positions and rotations)."""
    dp = [
        float(np.linalg.norm(a[0].translation() - b[0].translation()))
        for a, b in zip(incremental, batch, strict=True)
    ]
    dr = [
        float(
            np.degrees(np.linalg.norm(gtsam.Rot3.Logmap(a[0].rotation().between(b[0].rotation()))))
        )
        for a, b in zip(incremental, batch, strict=True)
    ]
    return {
        "max_position_difference_m": max(dp),
        "rms_position_difference_m": float(np.sqrt(np.mean(np.square(dp)))),
        "max_rotation_difference_deg": max(dr),
        "graph_error_incremental": float(graph.error(v_inc)),
        "graph_error_batch": float(graph.error(v_batch)),
    }

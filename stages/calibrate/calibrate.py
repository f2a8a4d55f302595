"""The calibration of one session, as a library call: views in, every method's estimate out.

Order of work: detect the target in every image and segment every view's
scans (once); search the stand's laser features with the nominal ``T_BS`` as
a guide when there is one; run the stand's own method (paper, hoang or
checkerboard); search the features again guided by that estimate (which
recovers views whose segments the first search could not place; never, unsaid,
losing the views the first estimate accepted) and run the methods again; the
joint refinement starts from the best of them.  On a chessboard the segments
are chosen across views instead (``board_consensus.py``), and joint does not
run when the views leave directions that only a prior holds.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.errors import CalibrationError, ConfigError
from hybridnav.datasets.geometry import invert_T
from hybridnav.datasets.progress import Progress, no_progress
from hybridnav.stages.calibrate.board_consensus import choose_board_segments
from hybridnav.stages.calibrate.checkerboard import calibrate_checkerboard
from hybridnav.stages.calibrate.config import CalibrateConfig, Method
from hybridnav.stages.calibrate.edge_response import (
    EdgeResponse,
    detect_edge_response,
    settings_for,
)
from hybridnav.stages.calibrate.hoang import calibrate_hoang
from hybridnav.stages.calibrate.joint import calibrate_joint
from hybridnav.stages.calibrate.observations import View
from hybridnav.stages.calibrate.paper import calibrate_paper
from hybridnav.stages.calibrate.results import MethodResult
from hybridnav.stages.calibrate.views import RawView, find_features, observe

APPLICABLE: dict[str, tuple[Method, ...]] = {
    "morozov2024": ("paper", "hoang", "joint"),
    "hoang2014": ("hoang", "joint"),
    "checkerboard": ("checkerboard", "joint"),
}
"""Methods per stand type; hoang runs on the modified stand too (its front plate is the
original stand's plate), which compares the two methods on the same views."""
BASE: dict[str, Method] = {
    "morozov2024": "paper",
    "hoang2014": "hoang",
    "checkerboard": "checkerboard",
}


@dataclass
class CalibrationRun:
    """Everything a calibration produced: views, per-method results and failures."""

    stand: object
    views: list[View]
    results: dict[str, MethodResult]
    failures: dict[str, str]
    """Method → why it could not give an answer (a ``CalibrationError`` message)."""
    guess: np.ndarray | None
    """The nominal ``T_CL`` used as a guide (never as the answer), if any."""
    timings: dict[str, float] = field(default_factory=dict)
    edge_response: EdgeResponse | None = None
    """The edge model chosen from the scans, with its evidence."""
    config: CalibrateConfig | None = None
    """The configuration the methods ran with (``auto`` settings resolved), for re-runs."""
    notes: list[str] = field(default_factory=list)
    """What the run decided that the user should know (e.g. a second search not taken)."""

    @property
    def chosen(self) -> str:
        """The method whose result is ``calibration.yaml``: joint when it ran."""
        if "joint" in self.results:
            return "joint"
        return next(iter(self.results))


def methods_to_run(stand_type: str, method: str) -> tuple[Method, ...]:
    """The methods ``--method`` asks for on this stand."""
    applicable = APPLICABLE[stand_type]
    if method == "all":
        return applicable
    if method not in applicable:
        raise ConfigError(
            "--method",
            f"'{method}' does not apply to a {stand_type} stand "
            f"(use {', '.join(applicable)} or all)",
        )
    return (method,)  # type: ignore[return-value]


def nominal_T_C_L(ds: Dataset, config: CalibrateConfig) -> np.ndarray | None:
    """``T_CL`` of the mounting drawing (sensor.yaml ``T_BS``), when there is one."""
    laser = ds.lasers[config.laser].T_BS
    if not config.use_nominal or laser is None:
        return None
    return invert_T(np.asarray(ds.cameras[config.camera].T_BS)) @ np.asarray(laser)


def run_method(
    method: str, views: list[View], stand, K: np.ndarray, start: np.ndarray, config: CalibrateConfig
) -> MethodResult:
    """One method from a known estimate (the bootstrap re-runs)."""
    if method == "joint":
        return calibrate_joint(views, stand, K, start, config)
    return _run_one(method, views, stand, K, start, config, None)  # type: ignore[arg-type]


def _run_one(
    method: Method, views, stand, K, guess, config, start: MethodResult | None
) -> MethodResult:
    if method == "paper":
        return calibrate_paper(views, stand, K, guess, config)
    if method == "hoang":
        return calibrate_hoang(views, stand, K, guess, config)
    if method == "checkerboard":
        return calibrate_checkerboard(views, K, guess, config)
    T0 = start.T_C_L if start is not None else guess
    assert T0 is not None
    return calibrate_joint(views, stand, K, T0, config)


def _guide(views: list[View], stand, K: np.ndarray, start: MethodResult, config) -> np.ndarray:
    """The estimate that guides the second feature search (tight tolerances): the joint
    refinement of the first search's views from the stand's own method, which on lasers whose
    edges the flat geometry reads centimetres off (first or last echo) is far the better."""
    try:
        return calibrate_joint(views, stand, K, start.T_C_L, config).T_C_L
    except CalibrationError:
        return start.T_C_L


def calibrate_views(
    raw: list[RawView], stand, K: np.ndarray, guess: np.ndarray | None, config: CalibrateConfig
) -> CalibrationRun:
    """All requested methods on already observed views."""
    wanted = methods_to_run(stand.type, config.method)
    base = BASE[stand.type]
    timings: dict[str, float] = {}
    notes: list[str] = []
    t0 = time.perf_counter()
    failures: dict[str, str] = {}
    start: MethodResult | None = None
    if base == "checkerboard":
        views, start = _checkerboard_first(raw, stand, K, guess, config, failures)
        response = detect_edge_response(views, config.laser_settings)
    else:
        views = find_features(raw, stand, guess, config)
        response = detect_edge_response(views, config.laser_settings)
        resolved = settings_for(response, config.laser_settings)
        if resolved != config.laser_settings:
            config = config.model_copy(update={"laser_settings": resolved})
            views = find_features(raw, stand, guess, config)
        try:
            start = _run_one(base, views, stand, K, guess, config, None)
        except CalibrationError as exc:
            failures[base] = str(exc)
        if start is not None:
            guide = _guide(views, stand, K, start, config)
            views = _second_search(raw, stand, views, start, guide, config, notes)
    timings["first pass"] = time.perf_counter() - t0
    helper = start.T_C_L if start is not None else guess
    results: dict[str, MethodResult] = {}
    for method in wanted:
        t0 = time.perf_counter()
        try:
            if method == "joint" and helper is None:
                raise CalibrationError(
                    f"joint: no starting estimate ({failures.get(base, base + ' failed')})"
                )
            if method == "joint" and start is not None and start.observability:
                held = start.observability["unobservable"]
                if held:
                    raise CalibrationError(
                        "joint: not run: the views leave "
                        + "; ".join(h.split(": held")[0] for h in held)
                        + " undetermined and joint has no prior for them ("
                        + f"{base} holds them at the prior, see calibrate_metrics.json)"
                    )
            if method == base == "checkerboard":
                if start is None:  # the first pass's failure stands: no second try from scratch
                    raise CalibrationError(failures[base])
                results[method] = start
            else:
                origin = results.get(base, start)
                results[method] = _run_one(method, views, stand, K, helper, config, origin)
            failures.pop(method, None)
        except CalibrationError as exc:
            failures[method] = str(exc)
        timings[method] = time.perf_counter() - t0
    failures = {m: why for m, why in failures.items() if m in wanted}
    if not results:
        raise CalibrationError("; ".join(failures.values()))
    return CalibrationRun(stand, views, results, failures, guess, timings, response, config, notes)


def _checkerboard_first(
    raw: list[RawView], stand, K, guess, config: CalibrateConfig, failures: dict[str, str]
) -> tuple[list[View], MethodResult | None]:
    """Board segments chosen across views, then the checkerboard method on them.

    No second, estimate-guided search follows: the consensus already judged every
    view against the estimate, and an estimate whose unobservable directions are
    prior values cannot judge a segment's position along them.
    """
    try:
        chosen = choose_board_segments(raw, stand, guess, config)
    except CalibrationError as exc:
        failures["checkerboard"] = str(exc)
        return find_features(raw, stand, guess, config), None
    try:
        start = calibrate_checkerboard(chosen.views, K, chosen.solution.T_C_L, config, guess)
    except CalibrationError as exc:
        failures["checkerboard"] = str(exc)
        return chosen.views, None
    return chosen.views, start


def _second_search(
    raw: list[RawView],
    stand,
    views: list[View],
    start: MethodResult,
    guide: np.ndarray,
    config,
    notes: list[str],
) -> list[View]:
    """The features searched again, guided by ``guide`` (``_guide``: the refined first
    estimate) — unless that would leave fewer than ``min_views`` of the views the first
    estimate accepted (then it says why)."""
    again = find_features(raw, stand, guide, config, estimate=True)
    kept = {v.t_ns for v in again if v.valid}
    first = [
        v for v in views if start.outcomes.get(v.t_ns, None) and start.outcomes[v.t_ns].accepted
    ]
    if sum(v.t_ns in kept for v in first) >= min(config.min_views, len(first)):
        return again
    reasons: dict[str, int] = {}
    for v in again:
        if v.reason and any(f.t_ns == v.t_ns for f in first):
            reasons[v.reason] = reasons.get(v.reason, 0) + 1
    notes.append(
        f"the search guided by the first estimate kept {sum(v.t_ns in kept for v in first)} of "
        f"the {len(first)} views it accepted ("
        + "; ".join(f"{n}× {r}" for r, n in reasons.items())
        + "): the first search's features are kept"
    )
    return views


def calibrate_dataset(
    ds: Dataset, config: CalibrateConfig, progress: Callable[[int, str], Progress] = no_progress
) -> tuple[CalibrationRun, list[RawView]]:
    """Observe every view of a calibration session and run the requested methods."""
    for name, kind in ((config.camera, ds.cameras), (config.laser, ds.lasers)):
        if name not in kind:
            raise ConfigError(
                "calibrate", f"no sensor {name} in {ds.root}", "calibrate.camera/laser"
            )
    if ds.info.stand is None:
        raise ConfigError("calibrate", f"{ds.root} has no stand in dataset.yaml")
    methods_to_run(ds.info.stand.type, config.method)  # refuse a wrong --method before any work
    t0 = time.perf_counter()
    raw = observe(ds, config, progress)
    t_obs = time.perf_counter() - t0
    camera = ds.cameras[config.camera]
    run = calibrate_views(raw, ds.info.stand, camera.K, nominal_T_C_L(ds, config), config)
    run.timings["observe"] = t_obs
    return run, raw

"""Simulate a navigation session: the rig driven through a scene, written as a native dataset.

The one call behind ``hybridnav simulate navigation``.  Time is simulated in
one-second chunks and every stream is written as it is generated (IMU rows,
ground-truth rows, scan rows, PNG files), so memory does not grow with the
session's length.  Each stream draws from its own random generator (spawned
from the seed), so switching a sensor on or off never changes the others.

Hardware (``rig.py``): cam0 at ``T_B_C`` (its ``T_BS`` is the truth); scan0's
``sensor.yaml`` carries the drawing's ``T_B_C · nominal_T_C_L`` while its beams
are cast through the true ``T_B_C · true_T_C_L`` (in ``groundtruth/calibration.yaml``
as ``T_CL``); the optional scan1 is declared exactly as mounted.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from functools import partial
from pathlib import Path

import numpy as np
from hybridnav.datasets.atomic import atomic_dir
from hybridnav.datasets.geometry import R_to_quat_wxyz, make_T
from hybridnav.datasets.groundtruth import StateTrajectory
from hybridnav.datasets.layout import DatasetInfo
from hybridnav.datasets.native_writer import LaserWriter, NativeWriter
from hybridnav.datasets.progress import Progress, no_progress
from hybridnav.datasets.sensors import CameraConfig
from hybridnav.datasets.simulate import rig
from hybridnav.datasets.simulate.frame_pipeline import FramePipeline
from hybridnav.datasets.simulate.gnss_fixes import GnssModel, GnssWriter, outage_windows, visible
from hybridnav.datasets.simulate.imu import ImuSimulator, imu_model
from hybridnav.datasets.simulate.navigation_options import (
    LANE_FIELDS,
    LANE_SCENES,
    NavigationSimConfig,
)
from hybridnav.datasets.simulate.route import plan_drive
from hybridnav.datasets.simulate.scene import LaneFeatures, Scene, build_scene
from hybridnav.datasets.simulate.sensors_render import (
    CameraModel,
    LaserModel,
    render_frame,
    render_scans,
)
from hybridnav.datasets.simulate.trajectory import SegmentTrajectory, VehicleTrajectory

START_NS = 1_700_000_000_000_000_000
"""Clock of the first sample: a 19-digit epoch time, as recorded datasets have."""

LASER_OFFSET_NS = 2_500_000
"""The lasers are not synchronised with the IMU and camera: their scans start 2.5 ms late."""

CHUNK_S = 1.0

R_B_V = np.array([[0.0, 0.0, -1.0], [0.0, 1.0, 0.0], [1.0, 0.0, 0.0]])
"""Vertical laser axes: x_V up (beam 0), y_V left, z_V backwards; its 270° fan sweeps the
plane across the car from 45° below the right horizon, over the roof, to 45° below the left."""


def T_B_V() -> np.ndarray:
    """The vertical laser (scan1) on the roof, 0.9 m above the IMU."""
    return make_T(R_B_V, np.array([0.0, 0.0, 0.9]))


@dataclass(frozen=True)
class Session:
    """A session's scene and trajectory, before any sensor is simulated."""

    config: NavigationSimConfig
    scene: Scene
    trajectory: VehicleTrajectory | SegmentTrajectory
    """The drive, or the segment of a longer one the session is cut from."""
    rngs: dict[str, np.random.Generator]
    gnss_outages: np.ndarray | None
    """(K, 2) outage windows in seconds when GNSS is simulated."""


STREAMS = ("scene", "route", "imu0", "scan0", "scan1", "cam0", "gnss0")


def make_session(config: NavigationSimConfig) -> Session:
    """Build the scene and plan the drive of ``config`` (cheap: no rendering)."""
    seeds = np.random.SeedSequence(config.seed).spawn(len(STREAMS))
    rngs = {name: np.random.default_rng(s) for name, s in zip(STREAMS, seeds, strict=True)}
    features = LaneFeatures(config.lane_features, config.feature_spacing_m)
    total_s = config.start_offset_s + config.duration_s
    scene = build_scene(config.scene, rngs["scene"], total_s, features)
    moving = config.start == "moving"
    drive = plan_drive(scene.roads, total_s, rngs["route"], moving)
    trajectory: VehicleTrajectory | SegmentTrajectory = drive
    if config.start_offset_s > 0.0:
        trajectory = SegmentTrajectory(drive, config.start_offset_s)
    outages = (
        outage_windows(GnssModel(sigma_m=config.gnss_sigma_m), config.duration_s, rngs["gnss0"])
        if config.gnss
        else None
    )
    return Session(config, scene, trajectory, rngs, outages)


def camera_config(config: NavigationSimConfig) -> CameraConfig:
    """The rig camera at ``image_scale`` (pixel centres kept at OpenCV's integer positions).

    Only used when the session has a camera (``camera_rate_hz > 0``).
    """
    base = rig.camera_config(config.camera_rate_hz or 1.0, config.camera_distortion)
    s = config.image_scale
    fx, fy, cx, cy = base.intrinsics
    w, h = base.resolution
    return CameraConfig(
        resolution=(round(w * s), round(h * s)),
        intrinsics=(fx * s, fy * s, (cx + 0.5) * s - 0.5, (cy + 0.5) * s - 0.5),
        distortion_model=base.distortion_model,
        distortion_coefficients=base.distortion_coefficients,
        rate_hz=base.rate_hz,
        T_BS=base.T_BS,
    )


def laser_models(config: NavigationSimConfig) -> dict[str, LaserModel]:
    """scan0 (declared nominal, cast true) and, when asked, scan1 (declared as mounted).

    Noise-free lasers still declare ``range_sigma`` (as the noise-free IMU declares its
    grade), so that estimators reading the dataset get a usable noise model.
    """
    noisy = not config.noise_free
    sub = 1 if config.noise_free else config.beam_sub_rays
    sigma, T_B_C = config.range_sigma, rig.T_B_C()
    models = {
        "scan0": LaserModel(
            rig.laser_config(sigma, T_B_C @ rig.nominal_T_C_L(), config.laser_rate_hz),
            T_B_C @ rig.true_T_C_L(),
            rig.LASER_DIVERGENCE_RAD,
            sub,
            noisy,
        )
    }
    if config.vertical_laser:
        models["scan1"] = LaserModel(
            rig.laser_config(sigma, T_B_V(), config.laser_rate_hz),
            T_B_V(),
            rig.LASER_DIVERGENCE_RAD,
            sub,
            noisy,
        )
    return models


def _sample_range(rate_hz: float, offset_ns: int, start: int, end_ns: int) -> np.ndarray:
    """Indices ``k >= start`` of the samples ``offset + round(k/rate)`` before ``end_ns``."""
    period = 1e9 / rate_hz
    stop = max(start, math.ceil((end_ns - offset_ns) / period) + 1)
    k = np.arange(start, stop)
    return k[offset_ns + np.rint(k * period) < end_ns]


def _times_ns(k: np.ndarray, rate_hz: float, offset_ns: int = 0) -> np.ndarray:
    """Session-relative sample times of indices ``k``, int64 ns."""
    return offset_ns + np.rint(k * (1e9 / rate_hz)).astype(np.int64)


class _Streams:
    """The open writers of one session and the per-sensor state carried across chunks."""

    def __init__(self, session: Session, writer: NativeWriter, root: Path) -> None:
        cfg = session.config
        self.session = session
        self.imu_rate = cfg.imu_rate_hz
        model = imu_model(cfg.imu_grade, cfg.imu_rate_hz, noisy=not cfg.noise_free)
        self.imu = ImuSimulator(model, session.rngs["imu0"])
        self.imu_out = writer.imu("imu0", model.config)
        truth = writer.ground_truth()
        truth.write_calibration(rig.true_T_C_L())
        session.scene.write_ply(truth.world_ply_path())
        self.states = truth.state_writer()
        self.lasers = {
            name: (model, writer.laser(name, model.config))
            for name, model in laser_models(cfg).items()
        }
        self.camera: CameraModel | None = None
        if cfg.camera_rate_hz > 0:
            self.camera = CameraModel(
                camera_config(cfg), cfg.supersample, 0.0 if cfg.noise_free else 2.0
            )
            self.frames = FramePipeline(writer.camera("cam0", self.camera.config).write)
            self.frame_seeds = np.random.SeedSequence(int(session.rngs["cam0"].integers(2**63)))
        self.gnss: GnssWriter | None = None
        if session.gnss_outages is not None:
            self.gnss_model = GnssModel(sigma_m=cfg.gnss_sigma_m)
            self.outages = session.gnss_outages
            self.gnss = GnssWriter(root, self.gnss_model)
        self.next = dict.fromkeys(["imu0", "cam0", "gnss0", *self.lasers], 0)

    def chunk(self, end_ns: int) -> None:
        """Simulate and write every sample before ``end_ns`` (session-relative)."""
        self._imu(end_ns)
        for name, (model, out) in self.lasers.items():
            self._laser(name, model, out, end_ns)
        if self.camera is not None:
            self._camera(self.camera, end_ns)
        if self.gnss is not None:
            self._gnss(self.gnss, end_ns)

    def _imu(self, end_ns: int) -> None:
        k = self._take("imu0", self.imu_rate, 0, end_ns)
        if not k.size:
            return
        t_ns = _times_ns(k, self.imu_rate)
        kin = self.session.trajectory.kinematics(t_ns * 1e-9)
        block = self.imu.measure(START_NS + t_ns, kin)
        self.imu_out.write(block.t_ns, block.gyro + 0.0, block.accel + 0.0)
        q = R_to_quat_wxyz(kin.R_W_B) + 0.0
        self.states.write(
            StateTrajectory(block.t_ns, kin.p_W_B + 0.0, q, kin.v_W_B + 0.0, block.b_g, block.b_a)
        )

    def _laser(self, name: str, model: LaserModel, out: LaserWriter, end_ns: int) -> None:
        k = self._take(name, model.config.rate_hz, LASER_OFFSET_NS, end_ns)
        if not k.size:
            return
        s = self.session
        t_ns = _times_ns(k, model.config.rate_hz, LASER_OFFSET_NS)
        ranges = render_scans(s.scene, s.trajectory, model, t_ns * 1e-9, s.rngs[name])
        for t, row in zip(t_ns, ranges, strict=True):
            out.write(START_NS + int(t), row)

    def _camera(self, camera: CameraModel, end_ns: int) -> None:
        """Frames go to the pipeline, each with its own generator (spawned in frame order)."""
        s, rate = self.session, camera.config.rate_hz
        for t in _times_ns(self._take("cam0", rate, 0, end_ns), rate):
            rng = np.random.default_rng(self.frame_seeds.spawn(1)[0])
            render = partial(render_frame, s.scene, s.trajectory, camera, t * 1e-9, rng)
            self.frames.submit(START_NS + int(t), render)

    def _gnss(self, gnss: GnssWriter, end_ns: int) -> None:
        s, rate = self.session, self.gnss_model.rate_hz
        t_ns = _times_ns(self._take("gnss0", rate, 0, end_ns), rate)
        t_ns = t_ns[visible(t_ns * 1e-9, self.outages)]
        if t_ns.size:
            p = s.trajectory.kinematics(t_ns * 1e-9).p_W_B
            if not s.config.noise_free:
                p = p + s.rngs["gnss0"].normal(0.0, self.gnss_model.sigma_m, p.shape)
            gnss.write(START_NS + t_ns, p)

    def _take(self, name: str, rate_hz: float, offset_ns: int, end_ns: int) -> np.ndarray:
        k = _sample_range(rate_hz, offset_ns, self.next[name], end_ns)
        if k.size:
            self.next[name] = int(k[-1]) + 1
        return k

    def finish(self) -> None:
        """Wait for the frames still being rendered or written."""
        if self.camera is not None:
            self.frames.finish()

    def close(self) -> None:
        if self.camera is not None:
            self.frames.close()
        self.states.close()
        if self.gnss is not None:
            self.gnss.close()


def dataset_info(session: Session, name: str) -> DatasetInfo:
    """``dataset.yaml``: the simulation's settings (and GNSS outages) as notes; the lane
    scenes' own options only for those scenes (a grid scene's notes stay as they were)."""
    exclude = {"name"} | (set() if session.config.scene in LANE_SCENES else set(LANE_FIELDS))
    notes: dict[str, object] = {
        "simulator": "hybridnav simulate navigation",
        **session.config.model_dump(mode="json", exclude=exclude),
    }
    if session.gnss_outages is not None:
        notes["gnss_outages_s"] = [[round(a, 3), round(b, 3)] for a, b in session.gnss_outages]
    return DatasetInfo(name=name, kind="navigation", notes=notes)


@contextlib.contextmanager
def _open_session(session: Session, root: Path, name: str) -> Iterator[_Streams]:
    """Writers for every stream of ``session`` under ``root``, closed on exit."""
    with NativeWriter(root, dataset_info(session, name)) as writer:
        streams = _Streams(session, writer, root)
        try:
            yield streams
        finally:
            streams.close()


def write_session(
    session: Session, out: Path | str, progress: Callable[[int, str], Progress] = no_progress
) -> Path:
    """Simulate every sensor of ``session`` and write the dataset atomically at ``out``."""
    out = Path(out)
    cfg = session.config
    duration_ns = round(cfg.duration_s * 1e9)
    chunks = math.ceil(duration_ns / (CHUNK_S * 1e9))
    bar = progress(chunks, f"simulating {cfg.duration_s:g} s of {cfg.scene} navigation")
    with atomic_dir(out) as tmp:
        with _open_session(session, tmp, cfg.name or out.name) as streams:
            for j in range(chunks):
                streams.chunk(min(round((j + 1) * CHUNK_S * 1e9), duration_ns))
                bar.advance()
            streams.finish()
        bar.close()
    return out


def simulate_navigation(
    config: NavigationSimConfig,
    out: Path | str,
    progress: Callable[[int, str], Progress] = no_progress,
) -> Path:
    """Simulate and write a navigation session.  Same config (seed included) -> byte-identical
    dataset; the output folder appears only once complete."""
    return write_session(make_session(config), out, progress)

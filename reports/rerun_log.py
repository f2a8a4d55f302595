"""The rerun recording (``recording.rrd``): all of hybridnav's rerun code is in this module.

rerun renames things between releases (this is written against rerun-sdk 0.41),
so nothing else imports it.  Layout (entity paths follow the frame tree,
SPEC section 2):

* ``world``: z up (``RIGHT_HAND_Z_UP``); ``world/body``: ``T_W_B`` over time (fused
  trajectory, or the truth when there is none; identity for a calibration session).
* ``world/body/cam0``: the camera's ``T_BS`` (static) and its ``Pinhole``;
  ``world/body/cam0/image``: the images (as stored, or JPEG); ``world/body/cam0/image/laser``: the
  laser points of the latest scan projected into the image through ``T_CL``.
* ``world/body/laser``: scan0 placed by ``T_B_C·T_CL`` (the calibration used) or its
  ``T_BS``; ``world/body/laser/scan``: its scans; a second laser is ``world/body/laser1``.
* ``world/stand`` (calibration sessions): the stand pose the camera measured in every
  view (the calibrate stage's ``calibration_stand_poses.csv``) and its outline;
  ``world/stand_truth``: the true pose and outline, when the session has a truth;
  ``world/trajectories/{gt,fused,imu_only}``; ``world/trajectories/fused/uncertainty``:
  the fused keyframes' position ellipsoids (3σ, from ``trajectory_fused_cov.csv``);
  ``world/map``.
* ``metrics/...``: position errors and NEES over time.

One timeline, ``time``, from the sensor timestamps (shown as a date for epoch
timestamps, as a duration for session-relative ones).  Bulk series (poses,
scans, scalars) are sent column-wise with ``send_columns``; images one by one.
The recording is not byte-identical between runs (rerun's chunk ids are unique
by design); its content is.
"""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path

import cv2
import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from hybridnav.datasets.calibration_file import Calibration, read_calibration
from hybridnav.datasets.dataset import Dataset
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.geometry import invert_T, quat_wxyz_to_xyzw, transform_points
from hybridnav.datasets.groundtruth import read_stand_poses
from hybridnav.datasets.progress import Progress
from hybridnav.datasets.records import CameraFrame, LaserScan
from hybridnav.datasets.sensors import CameraConfig
from hybridnav.datasets.stands import (
    CheckerboardStand,
    RingStand,
    plate_polygons_O,
)
from hybridnav.reports.collect import Collected
from hybridnav.reports.config import ReportConfig
from hybridnav.stages.fuse.evaluate import FUSED_COV, TRAJECTORIES
from hybridnav.stages.fuse.metrics import read_covariances, read_tum
from hybridnav.stages.map.extrinsics import laser_mounts
from matplotlib import colormaps
from scipy.spatial.transform import Rotation

TIMELINE = "time"
EPOCH_NS = 10**18
"""Timestamps beyond this (year 2001) are wall-clock epochs, shown as dates."""
TRAJECTORY_COLORS = {"gt": (40, 40, 40), "fused": (31, 119, 180), "imu_only": (214, 39, 40)}
STAND_COLOR = (255, 140, 0)
STAND_TRUTH_COLOR = (40, 40, 40)
SCAN_BLOCK = 200
"""Scans sent per ``send_columns`` call (bounds the memory of long sessions)."""


class _Time:
    """The one timeline: int nanoseconds as a timestamp or a duration."""

    def __init__(self, epoch: bool) -> None:
        self.epoch = epoch

    def column(self, t_ns: np.ndarray) -> rr.TimeColumn:
        t = np.asarray(t_ns, dtype=np.int64)
        if self.epoch:
            return rr.TimeColumn(TIMELINE, timestamp=t.astype("datetime64[ns]"))
        return rr.TimeColumn(TIMELINE, duration=t.astype("timedelta64[ns]"))

    def set(self, rec: rr.RecordingStream, t_ns: int) -> None:
        if self.epoch:
            rec.set_time(TIMELINE, timestamp=np.datetime64(int(t_ns), "ns"))
        else:
            rec.set_time(TIMELINE, duration=np.timedelta64(int(t_ns), "ns"))


def _transform(T: np.ndarray) -> rr.Transform3D:
    return rr.Transform3D(translation=T[:3, 3], mat3x3=T[:3, :3])


def _range_colors(r: np.ndarray, r_max: float) -> np.ndarray:
    rgba = colormaps["turbo"](np.clip(r / max(r_max, 1e-3), 0.0, 1.0))
    return (rgba[:, :3] * 255).astype(np.uint8)


def _blueprint(kind: str) -> rrb.Blueprint:
    side = rrb.Vertical(
        rrb.Spatial2DView(origin="world/body/cam0", name="cam0 with laser points"),
        rrb.TimeSeriesView(origin="metrics", name="errors"),
        row_shares=[3, 2],
    )
    main = rrb.Spatial3DView(
        origin="world",
        name="calibration stand" if kind == "calibration" else "world, map and trajectories",
    )
    return rrb.Blueprint(rrb.Horizontal(main, side, column_shares=[3, 2]), collapse_panels=True)


def mounts_used(ds: Dataset, c: Collected) -> dict[str, np.ndarray]:
    """``T_B_L`` of every laser as the run used it (the chosen calibration for its laser)."""
    calibration = None
    if c.estimates and ds.info.kind == "calibration":
        info = c.estimates[0].info
        calibration = Calibration(
            c.estimates[0].T_C_L, str(info.get("camera", "cam0")), str(info.get("laser", "scan0"))
        )
    elif c.metrics["dataset"]["calibration"] is not None:
        calibration = read_calibration(Path(c.metrics["dataset"]["calibration"]))
    return laser_mounts(ds, tuple(ds.lasers), calibration)[0]


def _laser_path(name: str) -> str:
    return "world/body/laser" if name == "scan0" else f"world/body/laser{name.removeprefix('scan')}"


def _log_static(rec: rr.RecordingStream, ds: Dataset, mounts: dict[str, np.ndarray]) -> None:
    rec.log("world", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)
    if "cam0" in ds.cameras:
        cam = ds.cameras["cam0"]
        fx, fy, cx, cy = cam.intrinsics
        rec.log("world/body/cam0", _transform(np.asarray(cam.T_BS)), static=True)
        rec.log(
            "world/body/cam0",
            rr.Pinhole(
                focal_length=[fx, fy],
                principal_point=[cx, cy],
                resolution=list(cam.resolution),
                camera_xyz=rr.ViewCoordinates.RDF,
                image_plane_distance=0.5,
            ),
            static=True,
        )
    for name, T in mounts.items():
        rec.log(_laser_path(name), _transform(T), static=True)


def _log_body(rec: rr.RecordingStream, ds: Dataset, c: Collected, time: _Time, hz: float) -> None:
    """``T_W_B`` over time from the densest trajectory the run has."""
    if ds.info.kind == "calibration":
        rec.log("world/body", _transform(np.eye(4)), static=True)
        return
    for name in ("trajectory_fused_dense.tum", "trajectory_fused.tum", "trajectory_gt.tum"):
        if (c.out_dir / name).is_file():
            traj = read_tum(c.out_dir / name)
            break
    else:
        return
    t_ns = np.round(np.asarray(traj.timestamps) * 1e9).astype(np.int64)
    step = max(1, round(len(t_ns) / max(1.0, (t_ns[-1] - t_ns[0]) * 1e-9 * hz)))
    keep = np.arange(0, len(t_ns), step)
    rec.send_columns(
        "world/body",
        indexes=[time.column(t_ns[keep])],
        columns=rr.Transform3D.columns(
            translation=np.asarray(traj.positions_xyz)[keep],
            quaternion=quat_wxyz_to_xyzw(np.asarray(traj.orientations_quat_wxyz)[keep]),
        ),
    )


def _project(
    cam: CameraConfig, T_C_L: np.ndarray, p_L: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """Pixel positions (inside the image) of laser points, and which points they are."""
    p_C = transform_points(T_C_L, p_L)
    front = p_C[:, 2] > 0.1
    if not np.any(front):
        return np.zeros((0, 2)), front
    uv, _ = cv2.projectPoints(p_C[front], np.zeros(3), np.zeros(3), cam.K, cam.dist)
    uv = uv.reshape(-1, 2)
    w, h = cam.resolution
    inside = (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
    keep = np.flatnonzero(front)[inside]
    mask = np.zeros(len(p_L), bool)
    mask[keep] = True
    return uv[inside], mask


class _ScanColumns:
    """Scans of one laser collected and sent column-wise in blocks."""

    def __init__(self, rec: rr.RecordingStream, path: str, time: _Time, r_max: float) -> None:
        self.rec, self.path, self.time, self.r_max = rec, path, time, r_max
        self.t: list[int] = []
        self.points: list[np.ndarray] = []

    def add(self, scan: LaserScan) -> None:
        self.t.append(scan.t_ns)
        self.points.append(scan.points_L().astype(np.float32))
        if len(self.t) >= SCAN_BLOCK:
            self.flush()

    def flush(self) -> None:
        if not self.t:
            return
        pts = np.concatenate(self.points)
        colors = _range_colors(np.linalg.norm(pts, axis=1), self.r_max)
        self.rec.send_columns(
            self.path,
            indexes=[self.time.column(np.asarray(self.t))],
            columns=rr.Points3D.columns(
                positions=pts, colors=colors, radii=np.full(len(pts), 0.02, np.float32)
            ).partition([len(p) for p in self.points]),
        )
        self.t, self.points = [], []


class _Overlay:
    """Laser points drawn on an image, from the scan nearest in time to it.

    The nearest scan may come after the image (a calibration view's scans follow its
    image), so an image's overlay waits for the next scan0 before it is drawn.
    """

    def __init__(
        self, rec: rr.RecordingStream, time: _Time, cam: CameraConfig, T_C_L: np.ndarray
    ) -> None:
        self.rec, self.time, self.cam, self.T_C_L = rec, time, cam, T_C_L
        self.before: LaserScan | None = None
        self.pending: int | None = None

    def image(self, t_ns: int) -> None:
        self.flush()
        self.pending = t_ns

    def scan(self, scan: LaserScan) -> None:
        if self.pending is not None:
            t = self.pending
            if self.before is None or abs(scan.t_ns - t) < abs(self.before.t_ns - t):
                self.before = scan
            self.flush()
        self.before = scan

    def flush(self) -> None:
        if self.pending is None or self.before is None:
            self.pending = None
            return
        p_L = self.before.points_L()
        uv, mask = _project(self.cam, self.T_C_L, p_L)
        r = np.linalg.norm(p_L[mask], axis=1)
        self.time.set(self.rec, self.pending)
        self.rec.log(
            "world/body/cam0/image/laser",
            rr.Points2D(uv, colors=_range_colors(r, 15.0), radii=2.0),
        )
        self.pending = None


def _log_streams(
    rec: rr.RecordingStream,
    ds: Dataset,
    mounts: dict[str, np.ndarray],
    time: _Time,
    config: ReportConfig,
    progress: Callable[[int, str], Progress],
) -> None:
    """Images (rate-limited), laser points on them, and scans (rate-limited)."""
    cam = ds.cameras.get("cam0")
    lasers = [n for n in ds.lasers if n in mounts]
    sensors = (["cam0"] if cam is not None else []) + lasers
    if not sensors:
        return
    r_max = {n: ds.lasers[n].range_max for n in lasers}
    columns = {n: _ScanColumns(rec, f"{_laser_path(n)}/scan", time, r_max[n]) for n in lasers}
    due = dict.fromkeys(sensors, -(2**62))
    period = {n: round(1e9 / config.rerun_scan_hz) for n in lasers}
    period["cam0"] = round(1e9 / config.rerun_image_hz)
    overlay = None
    if cam is not None and "scan0" in mounts:
        overlay = _Overlay(rec, time, cam, invert_T(np.asarray(cam.T_BS)) @ mounts["scan0"])
    bar = progress(ds.record_counts.get("cam0", 0), "report: rerun recording")
    for record in ds.stream(sensors):
        if isinstance(record, CameraFrame):
            bar.advance()
        elif isinstance(record, LaserScan) and record.sensor == "scan0" and overlay is not None:
            overlay.scan(record)
        if record.t_ns < due[record.sensor]:
            continue
        due[record.sensor] = record.t_ns + period[record.sensor]
        if isinstance(record, LaserScan):
            columns[record.sensor].add(record)
        elif isinstance(record, CameraFrame) and cam is not None:
            _log_image(rec, record, time, config.rerun_jpeg_quality)
            if overlay is not None:
                overlay.image(record.t_ns)
    if overlay is not None:
        overlay.flush()
    for col in columns.values():
        col.flush()
    bar.close()


PASS_THROUGH = {".png": "image/png", ".jpg": "image/jpeg", ".jpeg": "image/jpeg"}
"""Image files logged as their stored bytes (rerun decodes them in the viewer)."""
PNG_BIT_DEPTH_BYTE = 24
"""Offset of the bit depth in a PNG (signature 8, IHDR length 4, type 4, width 4, height 4)."""


def stored_image(frame: CameraFrame) -> tuple[bytes, str] | None:
    """The frame's file bytes and media type when rerun can show them as they are: an
    8-bit PNG or a JPEG file.  Anything else (a bag message, a 16-bit PNG) is None."""
    path = Path(frame.source)
    media = PASS_THROUGH.get(path.suffix.lower())
    if media is None or not path.is_file():
        return None
    data = path.read_bytes()
    if media == "image/png" and (len(data) <= PNG_BIT_DEPTH_BYTE or data[PNG_BIT_DEPTH_BYTE] != 8):
        return None
    return data, media


def _log_image(rec: rr.RecordingStream, frame: CameraFrame, time: _Time, quality: int) -> None:
    """One image: the stored bytes when rerun can show them (no decoding, no re-encoding,
    no loss), otherwise decoded and JPEG-encoded at ``quality``."""
    stored = stored_image(frame)
    if stored is None:
        try:
            image = frame.image()
        except DatasetError:
            return  # an image the reader's checks passed but that does not decode
        if image.dtype == np.uint16:
            image = (image >> 8).astype(np.uint8)
        ok, jpeg = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, quality])
        if not ok:
            return
        stored = jpeg.tobytes(), "image/jpeg"
    time.set(rec, frame.t_ns)
    rec.log("world/body/cam0/image", rr.EncodedImage(contents=stored[0], media_type=stored[1]))


def _stand_outline_O(stand: object) -> list[np.ndarray]:
    """Closed polygons (x, y, z in O) of the stand's plates and ring tabs."""

    if not isinstance(stand, CheckerboardStand | RingStand):
        return []
    strips = [np.vstack([poly, poly[:1]]) for poly in plate_polygons_O(stand)]
    if not isinstance(stand, RingStand):
        return strips
    angle = np.linspace(0.0, 2 * np.pi, 33)
    for centre in stand.ring_centres_O():
        circle = np.column_stack([np.cos(angle), np.sin(angle)]) * stand.r_out + centre[1:]
        strips.append(np.column_stack([np.zeros(len(circle)), circle]))
    return strips


def _log_stand(rec: rr.RecordingStream, ds: Dataset, c: Collected, time: _Time) -> None:
    """The stand pose of every view (``T_W_O = T_B_C·T_C_O``, body fixed) with its outline:
    as measured (``world/stand``) and, with a truth, as it was (``world/stand_truth``)."""
    if "cam0" not in ds.cameras:
        return
    measured = c.out_dir / "calibration_stand_poses.csv"
    gt = ds.ground_truth
    sources = {
        "world/stand": (read_stand_poses(measured) if measured.is_file() else None, STAND_COLOR),
        "world/stand_truth": (gt.stand_poses if gt is not None else None, STAND_TRUTH_COLOR),
    }
    T_B_C = np.asarray(ds.cameras["cam0"].T_BS)
    strips = _stand_outline_O(ds.info.stand)
    for path, (poses, color) in sources.items():
        if poses is None or not len(poses.t_ns):
            continue
        T_W_O = np.einsum("ij,njk->nik", T_B_C, poses.T_C_O)
        rec.send_columns(
            path,
            indexes=[time.column(poses.t_ns)],
            columns=rr.Transform3D.columns(translation=T_W_O[:, :3, 3], mat3x3=T_W_O[:, :3, :3]),
        )
        if strips:
            rec.log(f"{path}/outline", rr.LineStrips3D(strips, colors=color), static=True)


def _log_paths(rec: rr.RecordingStream, c: Collected) -> None:
    for name, p in c.paths.items():
        rec.log(
            f"world/trajectories/{name}",
            rr.LineStrips3D([p], colors=TRAJECTORY_COLORS[name], radii=0.05),
            static=True,
        )


FUSED_TUM = TRAJECTORIES["fused"]
UNCERTAINTY_SIGMAS = 3.0
"""The fused keyframes' position ellipsoids are drawn at this many σ."""
MAX_ELLIPSOIDS = 2000
"""At most this many keyframe ellipsoids (evenly decimated): enough to see the uncertainty
grow and shrink along a drive, few enough for the viewer."""


def position_ellipsoids(
    poses: np.ndarray, covariances: np.ndarray
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centres, half sizes (``UNCERTAINTY_SIGMAS`` σ) and xyzw quaternions of the position
    uncertainty of each pose, in the world frame.

    The marginal covariance is in the body frame (GTSAM Pose3 tangent, rotation then
    translation), so its position block is turned into W by ``R_W_B``; its eigenvectors
    are the ellipsoid's axes.  Poses whose covariance is not finite are left out.
    """
    keep = np.all(np.isfinite(covariances.reshape(len(covariances), -1)), axis=1)
    poses, covariances = poses[keep], covariances[keep]
    R = poses[:, :3, :3]
    cov_W = R @ covariances[:, 3:, 3:] @ np.transpose(R, (0, 2, 1))
    values, axes = np.linalg.eigh(0.5 * (cov_W + np.transpose(cov_W, (0, 2, 1))))
    axes[np.linalg.det(axes) < 0, :, 2] *= -1.0  # a rotation, not a reflection
    half = UNCERTAINTY_SIGMAS * np.sqrt(np.clip(values, 0.0, None))
    quats = Rotation.from_matrix(axes).as_quat()
    return poses[:, :3, 3], half, quats


def _log_uncertainty(rec: rr.RecordingStream, c: Collected) -> None:
    """``world/trajectories/fused/uncertainty``: each fused keyframe's position ellipsoid."""
    tum, cov_csv = c.out_dir / FUSED_TUM, c.out_dir / FUSED_COV
    if not (tum.is_file() and cov_csv.is_file()):
        return
    poses = np.asarray(read_tum(tum).poses_se3)
    _, covariances = read_covariances(cov_csv)
    if len(poses) == 0 or len(poses) != len(covariances):
        return
    step = max(1, -(-len(poses) // MAX_ELLIPSOIDS))
    centres, half, quats = position_ellipsoids(poses[::step], covariances[::step])
    if len(centres) == 0:
        return
    rec.log(
        "world/trajectories/fused/uncertainty",
        rr.Ellipsoids3D(
            centers=centres,
            half_sizes=half,
            quaternions=quats,
            colors=TRAJECTORY_COLORS["fused"],
            fill_mode=rr.components.FillMode.MajorWireframe,
        ),
        static=True,
    )


def _log_map(rec: rr.RecordingStream, c: Collected, limit: int) -> None:
    cloud = c.cloud
    if cloud is None or len(cloud.points_W) == 0:
        return
    keep = np.linspace(0, len(cloud.points_W) - 1, min(limit, len(cloud.points_W))).astype(int)
    rec.log(
        "world/map",
        rr.Points3D(cloud.points_W[keep], colors=cloud.rgb[keep], radii=0.03),
        static=True,
    )


def _log_metrics(rec: rr.RecordingStream, c: Collected, time: _Time) -> None:
    for e in c.evals:
        rec.send_columns(
            f"metrics/position_error/{e.name}",
            indexes=[time.column(np.round(e.t_s * 1e9).astype(np.int64))],
            columns=rr.Scalars.columns(scalars=e.ape_aligned_m),
        )
    if c.consistency is not None:
        rec.send_columns(
            "metrics/nees",
            indexes=[time.column(np.round(c.consistency.t_s * 1e9).astype(np.int64))],
            columns=rr.Scalars.columns(scalars=c.consistency.nees),
        )


def _epoch(ds: Dataset, c: Collected) -> bool:
    inspect = c.metrics["inspect"] or {}
    t0 = inspect.get("t_first_ns")
    return t0 is not None and t0 >= EPOCH_NS


def write_recording(
    ds: Dataset,
    c: Collected,
    path: Path,
    config: ReportConfig,
    progress: Callable[[int, str], Progress],
) -> None:
    """Write ``recording.rrd`` for one dataset (layout in the module docstring).

    rerun's own file sink writes from a thread of its own, which deadlocked on a full disk
    (issue 23): here rerun encodes into memory and this process writes the bytes once
    everything is logged, so a full or read-only disk is an ``OSError`` at once, which
    the runner reports as one line with the earlier outputs intact.  (rerun's binary
    stream cannot be drained piecewise into one file: every read is a whole RRD stream.)
    """
    rec = rr.RecordingStream(
        "hybridnav", recording_id=f"hybridnav-{ds.name}", send_properties=False
    )
    rec.set_log_time_enabled(False)
    rec.set_log_tick_enabled(False)
    memory = rec.memory_recording()
    try:
        rec.send_blueprint(_blueprint(ds.info.kind), make_active=False, make_default=True)
        rec.send_recording_name(ds.name)
        time = _Time(_epoch(ds, c))
        mounts = mounts_used(ds, c)
        _log_static(rec, ds, mounts)
        _log_body(rec, ds, c, time, config.rerun_pose_hz)
        _log_stand(rec, ds, c, time)
        _log_paths(rec, c)
        _log_uncertainty(rec, c)
        _log_map(rec, c, config.rerun_map_points)
        _log_metrics(rec, c, time)
        _log_streams(rec, ds, mounts, time, config, progress)
        write_bytes(path, memory.drain_as_bytes())
    finally:
        rec.disconnect()


def write_bytes(path: Path, data: bytes) -> None:
    """Write the encoded recording (an ``OSError`` on a full or read-only disk)."""
    with open(path, "wb") as fh:
        fh.write(data)

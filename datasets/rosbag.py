"""ROS 1 bags, ROS 2 bags and MCAP files read as a ``Dataset``, through rosbags' ``AnyReader``.

Opening reads the bag's index and the first message of every chosen topic
(for the laser geometry, the camera intrinsics and the frame ids); each
sensor's stream is a factory that opens the bag again and walks that
topic's messages, so a long bag is never loaded.  Records are time-stamped
with ``header.stamp`` (integer ns) unless ``use_bag_time`` is set.

A range at or beyond ``range_max`` is no return: REP 117 drivers write +inf,
older ones ``range_max`` itself (the backpack bags hold thousands of exactly
60.0 m), so unlike the native layout the upper limit is exclusive here.

What is skipped and what is an error (docs/formats.md, "Error or skip"): a bag
that cannot be opened or stops mid-way (truncated), a requested topic that
is missing, and an unsupported image encoding are errors; a message whose
stamp is not after the previous one, a NaN/inf IMU sample, a scan with a
different beam count and an image message that cannot be decoded are
counted skips.
"""

from __future__ import annotations

import contextlib
import struct
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import numpy as np
from hybridnav.datasets.bag_extras import (
    NAVSAT_TYPES,
    POSE_TYPES,
    TF_TYPES,
    StaticTree,
    read_navsat,
    read_pose_truth,
    static_tree,
    tf_extrinsics,
    truth_states,
)
from hybridnav.datasets.camchain import CamchainCamera, load_camchain
from hybridnav.datasets.dataset import Dataset, Skip, SourceFormat
from hybridnav.datasets.errors import ConfigError, DatasetError, InputError
from hybridnav.datasets.extrinsics import load_extrinsics
from hybridnav.datasets.groundtruth import GroundTruth
from hybridnav.datasets.layout import DatasetInfo
from hybridnav.datasets.records import CameraFrame, ImuSample, LaserScan, Record
from hybridnav.datasets.ros_messages import (
    camera_config,
    image_from_msg,
    image_problem,
    imu_vectors,
    laser_config,
    scan_arrays,
    stamp_ns,
)
from hybridnav.datasets.sensors import CameraConfig, ImuConfig, LaserConfig, parse_model
from hybridnav.datasets.topics import (
    BagOptions,
    ImuNoise,
    TopicInfo,
    TopicSelection,
    select_topics,
)
from hybridnav.datasets.yamlio import load_yaml
from rosbags.highlevel import AnyReader, AnyReaderError
from rosbags.rosbag1 import ReaderError as Rosbag1Error
from rosbags.rosbag2 import ReaderError as Rosbag2Error
from rosbags.serde import SerdeError

BAG_ERRORS = (
    AnyReaderError,
    Rosbag1Error,
    Rosbag2Error,
    SerdeError,
    struct.error,
    EOFError,
    OSError,
    ValueError,
    KeyError,
    IndexError,
)
"""What rosbags and its storage back-ends raise on a truncated or corrupt file."""

Convert = Callable[[Any, str, int, int, str], Record | str]
"""(message, msgtype, t_ns, index, record) -> a record, or the reason to skip the message."""


@contextlib.contextmanager
def open_reader(path: Path) -> Iterator[AnyReader]:
    """An open ``AnyReader``; failing to open becomes one ``DatasetError`` line."""
    reader = AnyReader([path])
    try:
        reader.open()
    except BAG_ERRORS as exc:
        raise DatasetError(path, f"cannot open the bag ({exc}); truncated or corrupt?") from exc
    try:
        yield reader
    finally:
        reader.close()


def _messages(
    reader: AnyReader, path: Path, topics: list[str]
) -> Iterator[tuple[str, int, Any, str, int]]:
    """``(topic, index, message, msgtype, bag time)`` of some topics in bag order, ``index``
    counting each topic's messages; read errors name the topic and message."""
    connections = [c for c in reader.connections if c.topic in topics]
    if not connections:  # rosbags reads an empty list as "every topic"
        return
    iterator = reader.messages(connections=connections)
    counts = dict.fromkeys(topics, 0)
    while True:
        try:
            item = next(iterator)
        except StopIteration:
            return
        except BAG_ERRORS as exc:
            at = ", ".join(f"topic {t} message {n}" for t, n in counts.items())
            raise DatasetError(
                path, f"cannot read the message ({exc}); the bag is truncated or corrupt", at
            ) from exc
        connection, t_bag, raw = item
        topic = connection.topic
        index = counts[topic]
        try:
            msg = reader.deserialize(raw, connection.msgtype)
        except BAG_ERRORS as exc:
            where = f"topic {topic} message {index}"
            raise DatasetError(path, f"cannot decode the message ({exc})", where) from exc
        counts[topic] = index + 1
        yield topic, index, msg, connection.msgtype, t_bag


def _first(reader: AnyReader, path: Path, topic: str) -> tuple[Any, str]:
    for _, _, msg, msgtype, _ in _messages(reader, path, [topic]):
        return msg, msgtype
    raise DatasetError(path, "topic has no messages", f"topic {topic}")


def _topic_infos(reader: AnyReader, path: Path) -> list[TopicInfo]:
    infos: dict[str, TopicInfo] = {}
    for c in reader.connections:
        known = infos.get(c.topic)
        if known is not None and known.msgtype != c.msgtype:
            raise DatasetError(
                path, f"topic {c.topic} carries both {known.msgtype} and {c.msgtype}"
            )
        count = c.msgcount + (known.count if known else 0)
        infos[c.topic] = TopicInfo(c.topic, c.msgtype, count)
    return list(infos.values())


def _imu_noise(options: BagOptions) -> tuple[ImuNoise | None, str | None]:
    """IMU noise (``None``: not given) and the Kalibr imu.yaml ``rostopic``."""
    if options.imu_yaml is not None:
        try:
            data = load_yaml(options.imu_yaml)
        except InputError as exc:
            raise ConfigError(exc.path, exc.problem, exc.record) from exc
        if not isinstance(data, dict):
            raise ConfigError(options.imu_yaml, "expected a Kalibr imu.yaml mapping")
        keys = ImuNoise.model_fields
        noise = parse_model(
            ImuNoise, {k: v for k, v in data.items() if k in keys}, options.imu_yaml
        )
        topic = data.get("rostopic")
        return noise, str(topic) if topic else None
    return options.imu_noise, None


def _rate(count: int, duration_ns: int) -> float:
    """Mean rate of a topic over the bag: messages / bag duration (1 Hz when undefined)."""
    return count * 1e9 / duration_ns if count > 1 and duration_ns > 0 else 1.0


def open_bag(path: Path, options: BagOptions, fmt: SourceFormat) -> Dataset:
    """Open a bag (ROS 1, ROS 2 folder, or MCAP file) as a ``Dataset``.

    Raises:
        DatasetError: the bag cannot be opened, lacks a requested topic, or a chosen
            topic's first message cannot describe its sensor.
        ConfigError: an extrinsics, camchain or imu.yaml file is malformed.
    """
    extrinsics = load_extrinsics(options.extrinsics) if options.extrinsics else None
    camchain = load_camchain(options.camchain) if options.camchain else {}
    if camchain and not options.cameras:
        topics = {name: cam.rostopic for name, cam in camchain.items() if cam.rostopic}
        options = options.model_copy(update={"cameras": topics})
    name = options.name or (path.name if path.is_dir() else path.stem)
    info = DatasetInfo(
        name=name, kind=options.kind, gravity=options.gravity, stand=options.stand,
        notes=f"read from the {fmt} file {path.name}",
    )  # fmt: skip
    ds = Dataset(root=path, info=info, source_format=fmt)
    noise, imu_topic = _imu_noise(options)
    if options.imu is None and imu_topic is not None:
        options = options.model_copy(update={"imu": imu_topic})
    with open_reader(path) as reader:
        infos = _topic_infos(reader, path)
        sel = select_topics(path, infos, options)
        if not (sel.imu or sel.lasers or sel.cameras):
            listing = ", ".join(f"{t.topic} ({t.msgtype})" for t in infos) or "no topics"
            raise DatasetError(
                path,
                "no sensor topic (sensor_msgs/Imu, LaserScan, MultiEchoLaserScan, Image or "
                f"CompressedImage); the bag has {listing}",
            )
        ds.warnings.extend(sel.warnings)
        counts = {t.topic: t.count for t in infos}
        duration = int(reader.duration)
        frames: dict[str, str] = {}
        firsts: dict[str, tuple[Any, str]] = {}
        chosen = {**({"imu0": sel.imu} if sel.imu else {}), **sel.lasers, **sel.cameras}
        for sensor, topic in chosen.items():
            firsts[sensor] = _first(reader, path, topic)
            frames[sensor] = options.frames.get(sensor) or str(firsts[sensor][0].header.frame_id)
        infos_msgs = {cam: _first(reader, path, t)[0] for cam, t in sel.camera_info.items()}
        body = options.body_frame or frames.get("imu0")

        def messages(topics: list[str]) -> Iterator[tuple[str, int, Any, str, int]]:
            return _messages(reader, path, topics)

        tree = StaticTree()
        if options.tf_static:
            tf = [t.topic for t in infos if t.msgtype in TF_TYPES]
            statics = [t for t in tf if t.rstrip("/").endswith("tf_static")]
            tree = static_tree(messages, statics, [t for t in tf if t not in statics])
        if extrinsics is None:
            extrinsics = tf_extrinsics(path, tree, body, frames)
        _read_gnss(ds, path, infos, options, messages)
        _read_truth(ds, path, infos, options, messages, tree, body)

    def T_BS(sensor: str) -> np.ndarray | None:
        return extrinsics.T_B_S(sensor, frames.get(sensor), body) if extrinsics else None

    makes: list[tuple] = []
    if sel.imu:
        if noise is None:
            ds.warnings.append("IMU noise not given (imu_noise or imu_yaml): EuRoC values used")
            noise = ImuNoise()
        T = T_BS("imu0")
        ds.imus["imu0"] = ImuConfig(
            **noise.model_dump(),
            rate_hz=_rate(counts[sel.imu], duration),
            T_BS=np.eye(4) if T is None else T,
        )
        _add_stream(ds, options, "imu0", sel.imu, counts, _imu_convert(ds, path), makes)
    for sensor, topic in sel.lasers.items():
        msg, msgtype = firsts[sensor]
        record = f"topic {topic} message 0"
        cfg = laser_config(msg, msgtype, _rate(counts[topic], duration), T_BS(sensor), path, record)
        if cfg.T_BS is None:
            ds.warnings.append(f"no extrinsics for {sensor} ({topic}): T_BS unknown")
        ds.lasers[sensor] = cfg
        _add_stream(
            ds, options, sensor, topic, counts, _laser_convert(ds, path, sensor, cfg), makes
        )
    for sensor, topic in sel.cameras.items():
        cfg = _camera(
            ds, path, sensor, topic, sel, infos_msgs, camchain, options.camchain, counts,
            duration, T_BS,
        )  # fmt: skip
        if cfg is None:
            continue
        msg, msgtype = firsts[sensor]
        problem = image_problem(msg, msgtype)
        if problem is not None and problem.startswith("unsupported"):
            raise DatasetError(path, problem, f"topic {topic} message 0")
        ds.cameras[sensor] = cfg
        _add_stream(ds, options, sensor, topic, counts, _camera_convert(ds, path, sensor), makes)
    ds.unordered = lambda: _read(path, [_TopicStream(*make) for make in makes])
    if extrinsics is not None and extrinsics.unused():
        unused = ", ".join(extrinsics.unused())
        ds.warnings.append(f"{extrinsics.path}: keys matching no sensor: {unused}")
    return ds


def _read_gnss(
    ds: Dataset,
    path: Path,
    infos: list[TopicInfo],
    options: BagOptions,
    messages: Callable[[list[str]], Iterator[tuple[str, int, Any, str, int]]],
) -> None:
    """``ds.gnss`` from the NavSatFix topic (named, or the one with most messages)."""
    navsats = sorted((t for t in infos if t.msgtype in NAVSAT_TYPES), key=lambda t: -t.count)
    topic = options.gnss
    if topic is not None and topic not in {t.topic for t in navsats}:
        raise DatasetError(path, f"no sensor_msgs/NavSatFix topic {topic!r} (requested for gnss)")
    if topic is None and not navsats:
        return
    topic = topic or navsats[0].topic
    read = read_navsat(messages, topic, stamp_ns)
    if read is None:
        ds.warnings.append(f"NavSatFix topic {topic}: no valid fix, no GNSS")
        return
    ds.gnss = read.fixes
    ds.sources["gnss"] = f"{path}:{topic}"
    lat, lon, alt = read.origin
    ds.warnings.append(
        f"GNSS from {topic}: {len(read.fixes)} fixes in ENU about lat {lat:.7f}, lon {lon:.7f}, "
        f"alt {alt:.2f} m" + (f"; {read.no_fix} without a fix left out" if read.no_fix else "")
    )


def _read_truth(
    ds: Dataset,
    path: Path,
    infos: list[TopicInfo],
    options: BagOptions,
    messages: Callable[[list[str]], Iterator[tuple[str, int, Any, str, int]]],
    tree: StaticTree,
    body: str | None,
) -> None:
    """``ds.ground_truth`` from the topic the mapping names (``ground_truth:``)."""
    topic = options.ground_truth
    if topic is None:
        return
    types = {t.topic: t.msgtype for t in infos}
    if types.get(topic) not in POSE_TYPES:
        found = types.get(topic, "missing")
        raise DatasetError(
            path, f"ground_truth topic {topic!r} is {found}, expected {' or '.join(POSE_TYPES)}"
        )
    truth = read_pose_truth(messages, topic, stamp_ns)
    if truth is None:
        raise DatasetError(path, "fewer than two poses", f"topic {topic}")
    T_X_B = np.eye(4)
    if truth.frame and body and truth.frame != body:
        linked = tree.T(truth.frame, body)
        if linked is None:
            ds.warnings.append(
                f"ground truth {topic} is of frame {truth.frame}, not linked to the body "
                f"{body} by static transforms: used as the body's pose"
            )
        else:
            T_X_B = linked
    ds.ground_truth = GroundTruth(states=truth_states(truth, T_X_B))
    ds.sources["ground_truth"] = f"{path}:{topic}"


def _camera(
    ds: Dataset,
    path: Path,
    sensor: str,
    topic: str,
    sel: TopicSelection,
    infos_msgs: dict[str, Any],
    camchain: dict[str, CamchainCamera],
    camchain_file: Path | None,
    counts: dict[str, int],
    duration: int,
    T_BS: Callable[[str], np.ndarray | None],
) -> CameraConfig | None:
    """The camera's config from its CameraInfo or the camchain; ``None`` drops the camera."""
    rate = _rate(counts[topic], duration)
    T = T_BS(sensor)
    if T is None and sensor in camchain and camchain[sensor].T_B_C is not None:
        T = camchain[sensor].T_B_C
    if T is None:
        ds.warnings.append(f"no extrinsics for {sensor} ({topic}): T_BS = identity")
        T = np.eye(4)
    if sensor in camchain:  # given explicitly: it beats what the bag says
        data = {**camchain[sensor].fields, "rate_hz": rate, "T_BS": T}
        ds.intrinsics_sources[sensor] = f"camchain {camchain_file}"
        if sensor in infos_msgs:
            ds.intrinsics_sources[sensor] += f" (CameraInfo {sel.camera_info[sensor]} not used)"
        return parse_model(CameraConfig, data, camchain_file or path)
    if sensor in infos_msgs:
        record = f"topic {sel.camera_info[sensor]} message 0"
        ds.intrinsics_sources[sensor] = f"CameraInfo {sel.camera_info[sensor]}"
        return camera_config(infos_msgs[sensor], rate, T, path, record)
    if sensor in sel.explicit_cameras:
        raise DatasetError(
            path,
            f"no intrinsics for {sensor}: no CameraInfo topic found (give camera_info: or "
            "camchain: in the topic mapping)",
            f"topic {topic}",
        )
    ds.warnings.append(f"camera topic {topic} left out: no CameraInfo or camchain intrinsics")
    return None


class _TopicStream:
    """Turns one topic's messages into one sensor's records, skipping what must be skipped."""

    def __init__(self, ds: Dataset, sensor: str, topic: str, bag_time: bool, convert: Convert):
        self.ds, self.sensor, self.topic = ds, sensor, topic
        self.bag_time, self.convert = bag_time, convert
        self.last: int | None = None

    def take(self, index: int, msg: Any, msgtype: str, t_bag: int) -> Record | None:
        """The record of message ``index``, or ``None`` when it is skipped (and counted)."""
        record = f"topic {self.topic} message {index}"
        t = int(t_bag) if self.bag_time else stamp_ns(msg)
        if self.last is not None and t <= self.last:
            what = "duplicate stamp" if t == self.last else "stamp before the previous message"
            self.ds.add_skip(Skip(self.sensor, self.ds.root, record, f"{what} ({t} ns)"))
            return None
        out = self.convert(msg, msgtype, t, index, record)
        if isinstance(out, str):
            self.ds.add_skip(Skip(self.sensor, self.ds.root, record, out))
            return None
        self.last = t
        return out


def _add_stream(
    ds: Dataset,
    options: BagOptions,
    sensor: str,
    topic: str,
    counts: dict[str, int],
    convert: Convert,
    makes: list[tuple],
) -> None:
    ds.sources[sensor] = f"{ds.root}:{topic}"
    ds.record_counts[sensor] = counts[topic]
    make = (ds, sensor, topic, options.use_bag_time, convert)
    ds.streams[sensor] = lambda: _read(ds.root, [_TopicStream(*make)])
    makes.append(make)


def _read(path: Path, streams: list[_TopicStream]) -> Iterator[Record]:
    """One pass over the bag for the given topics, yielding their records in bag order."""
    by_topic = {s.topic: s for s in streams}
    with open_reader(path) as reader:
        for topic, index, msg, msgtype, t_bag in _messages(reader, path, list(by_topic)):
            out = by_topic[topic].take(index, msg, msgtype, t_bag)
            if out is not None:
                yield out


def _imu_convert(ds: Dataset, path: Path) -> Convert:
    def convert(msg: Any, msgtype: str, t: int, index: int, record: str) -> Record | str:
        gyro, accel = imu_vectors(msg)
        if not (np.all(np.isfinite(gyro)) and np.all(np.isfinite(accel))):
            return "NaN or inf in IMU sample"
        return ImuSample(t, gyro, accel, "imu0")

    return convert


def _laser_convert(ds: Dataset, path: Path, sensor: str, cfg: LaserConfig) -> Convert:
    def convert(msg: Any, msgtype: str, t: int, index: int, record: str) -> Record | str:
        ranges, intensities = scan_arrays(msg, msgtype)
        if ranges.shape[0] != cfg.num_beams:
            return f"{ranges.shape[0]} beams, the topic's first scan has {cfg.num_beams}"
        with np.errstate(invalid="ignore"):
            ranges[~((ranges >= cfg.range_min) & (ranges < cfg.range_max))] = np.nan
        return LaserScan(
            t_ns=t,
            ranges=ranges,
            angle_min=cfg.angle_min,
            angle_increment=cfg.angle_increment,
            time_increment=cfg.time_increment,
            intensities=intensities,
            sensor=sensor,
            index=index,
        )

    return convert


def _camera_convert(ds: Dataset, path: Path, sensor: str) -> Convert:
    def convert(msg: Any, msgtype: str, t: int, index: int, record: str) -> Record | str:
        problem = image_problem(msg, msgtype)
        if problem is not None:
            return problem

        def load() -> np.ndarray:
            return image_from_msg(msg, msgtype, path, record)

        return CameraFrame(t, f"{path}:{record}", load, sensor, index)

    return convert

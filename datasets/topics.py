"""How a ROS bag maps onto hybridnav's sensors: options, the mapping file, the topic choice.

A bag has topics, a native dataset has sensors (``imu0``, ``scan0``,
``cam0``); ``BagOptions`` says which topic is which sensor and gives what a
bag does not carry (extrinsics, IMU noise, the dataset's name, kind and
stand).  Whatever is not given is chosen from the bag's topics and message
types by ``select_topics`` with one documented rule, so that a plain
``hybridnav inspect my.bag`` works and a mapping file is only needed to
override it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Literal

from hybridnav.datasets.confine import confine_read
from hybridnav.datasets.errors import ConfigError, DatasetError, InputError
from hybridnav.datasets.layout import DEFAULT_GRAVITY
from hybridnav.datasets.sensors import NonNegativeFloat, validation_problem
from hybridnav.datasets.stands import Stand
from hybridnav.datasets.yamlio import load_yaml
from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    ValidationError,
    field_validator,
    model_validator,
)

IMU_TYPES = ("sensor_msgs/msg/Imu",)
LASER_TYPES = ("sensor_msgs/msg/LaserScan", "sensor_msgs/msg/MultiEchoLaserScan")
IMAGE_TYPES = ("sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage")
CAMERA_INFO_TYPES = ("sensor_msgs/msg/CameraInfo",)

_LASER_NAME = re.compile(r"scan\d+")
_CAMERA_NAME = re.compile(r"cam\d+")


class ImuNoise(BaseModel):
    """IMU noise in Kalibr's names and units (continuous-time densities).

    The defaults are those of the ADIS16448 in EuRoC's ``imu0/sensor.yaml``, a
    common starting point; a bag carries no noise figures, so a warning says
    when they were used.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    gyroscope_noise_density: NonNegativeFloat = 1.6968e-04
    """rad/s/√Hz."""
    gyroscope_random_walk: NonNegativeFloat = 1.9393e-05
    """rad/s²/√Hz."""
    accelerometer_noise_density: NonNegativeFloat = 2.0000e-03
    """m/s²/√Hz."""
    accelerometer_random_walk: NonNegativeFloat = 3.0000e-03
    """m/s³/√Hz."""


class BagOptions(BaseModel):
    """Options for reading a ROS 1 bag, a ROS 2 bag or an MCAP file as a dataset.

    Every field is optional.  Sensor names follow the native layout
    (``imu0``, ``scan<N>``, ``cam<N>``).  Paths given in a mapping file are
    relative to that file.
    """

    model_config = ConfigDict(frozen=True, extra="forbid")

    imu: str | None = None
    """IMU topic (becomes ``imu0``); chosen automatically when not given."""
    lasers: dict[str, str] = Field(default_factory=dict)
    """Laser sensor name -> topic (``LaserScan`` or ``MultiEchoLaserScan``)."""
    cameras: dict[str, str] = Field(default_factory=dict)
    """Camera sensor name -> image topic (``Image`` or ``CompressedImage``)."""
    camera_info: dict[str, str] = Field(default_factory=dict)
    """Camera sensor name -> ``CameraInfo`` topic giving its intrinsics."""
    auto_select: bool = True
    """Choose the topics of every kind not given above from the bag (see ``select_topics``);
    ``false`` reads only the topics named here."""
    extrinsics: Path | None = None
    """``T_BS`` of every sensor: a YAML file (sensor name -> ``T_BS`` matrix) or a URDF."""
    frames: dict[str, str] = Field(default_factory=dict)
    """Sensor name -> URDF link, for messages whose ``header.frame_id`` is empty or wrong."""
    body_frame: str | None = None
    """URDF link of the body B; by default the IMU's ``frame_id`` (the URDF root without IMU)."""
    camchain: Path | None = None
    """A Kalibr ``camchain.yaml`` giving camera intrinsics (and ``T_cam_imu``)."""
    imu_noise: ImuNoise | None = None
    """IMU noise densities; EuRoC's values (with a warning) when not given."""
    imu_yaml: Path | None = None
    """A Kalibr ``imu.yaml`` to take the IMU noise from instead of ``imu_noise``."""
    use_bag_time: bool = False
    """Time-stamp records with the bag's receive time instead of ``header.stamp``."""
    gnss: str | None = None
    """``sensor_msgs/NavSatFix`` topic read as ``Dataset.gnss``; by default the NavSatFix
    topic with most messages (``datasets.bag_extras``)."""
    ground_truth: str | None = None
    """``nav_msgs/Odometry`` or ``geometry_msgs/PoseStamped`` topic read as the ground-truth
    trajectory of the body (for the report and the evaluation); never chosen automatically,
    since odometry is not truth unless the user says so."""
    tf_static: bool = True
    """Without ``extrinsics``, take ``T_BS`` from ``/tf_static`` and the unchanging
    transforms of ``/tf`` (``datasets.bag_extras``)."""
    name: str | None = None
    """Dataset name; by default the bag's file name without its suffix."""
    kind: Literal["calibration", "navigation"] = "navigation"
    """What the session is; a calibration session also needs ``stand``."""
    stand: Stand | None = None
    """The calibration stand, as in ``dataset.yaml``."""
    gravity: float = Field(DEFAULT_GRAVITY, gt=0.0, allow_inf_nan=False)
    """Magnitude of gravity (m/s²)."""

    @field_validator("lasers")
    @classmethod
    def _laser_names(cls, v: dict[str, str]) -> dict[str, str]:
        return _check_names(v, _LASER_NAME, "scan<N>")

    @field_validator("cameras", "camera_info")
    @classmethod
    def _camera_names(cls, v: dict[str, str]) -> dict[str, str]:
        return _check_names(v, _CAMERA_NAME, "cam<N>")

    @model_validator(mode="after")
    def _stand_for_calibration(self) -> BagOptions:
        if self.kind == "calibration" and self.stand is None:
            raise ValueError("kind: calibration needs a stand: {type: ...}")
        return self


def _check_names(mapping: dict[str, str], pattern: re.Pattern[str], form: str) -> dict[str, str]:
    for name in mapping:
        if not pattern.fullmatch(name):
            raise ValueError(f"sensor name {name!r} must look like {form}")
    return mapping


_PATH_KEYS = ("extrinsics", "camchain", "imu_yaml")


def load_bag_options(path: Path | str) -> BagOptions:
    """Read a topic mapping file (YAML, the fields of ``BagOptions``).

    Raises:
        ConfigError: an unreadable file, an unknown key or a value of the wrong type,
            naming the file and the key.
    """
    path = Path(path)
    try:
        data: Any = load_yaml(path)
    except InputError as exc:
        raise ConfigError(exc.path, exc.problem, exc.record) from exc
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected a mapping of keys, got {type(data).__name__}")
    data = dict(data)
    for key in _PATH_KEYS:
        if isinstance(data.get(key), str):
            # The mapping file's folder is the one extra root a bag dataset declares:
            # what it names must stay inside it (docs/safety.md).
            try:
                data[key] = str(confine_read(path.parent / data[key], [path.parent], key))
            except DatasetError as exc:
                raise ConfigError(path, exc.problem, f"key '{key}'") from exc
    try:
        return BagOptions.model_validate(data)
    except ValidationError as exc:
        key, problem = validation_problem(exc)
        raise ConfigError(path, problem, f"key '{key}'") from exc


@dataclass(frozen=True)
class TopicInfo:
    """One topic of a bag: its name, message type and message count."""

    topic: str
    msgtype: str
    count: int


@dataclass
class TopicSelection:
    """Which topic feeds which sensor, and what the choice had to assume."""

    imu: str | None = None
    lasers: dict[str, str] = field(default_factory=dict)
    cameras: dict[str, str] = field(default_factory=dict)
    camera_info: dict[str, str] = field(default_factory=dict)
    explicit_cameras: frozenset[str] = frozenset()
    """Cameras the user named (a missing intrinsic source is then an error, not a drop)."""
    warnings: list[str] = field(default_factory=list)


def _namespace(topic: str) -> str:
    base = topic.removesuffix("/compressed")
    return base.rsplit("/", 1)[0]


def select_topics(bag: Path, topics: list[TopicInfo], options: BagOptions) -> TopicSelection:
    """Map the bag's topics onto sensors: given topics first, then the automatic rule.

    The rule, for each kind the options leave empty (and ``auto_select`` on):

    * IMU: the one ``Imu`` topic; of several, the one with most messages (ties by name).
    * lasers: every ``LaserScan``/``MultiEchoLaserScan`` topic, sorted by name, as
      ``scan0``, ``scan1``, ...
    * cameras: every ``Image``/``CompressedImage`` topic sorted by name as ``cam0``, ...,
      leaving out ``T/compressed`` when the raw ``T`` is there too.
    * camera info: the ``CameraInfo`` topic in the camera's namespace (``/ns/image_raw`` ->
      ``/ns/camera_info``), or the only one when there is one camera and one info topic.

    Raises:
        DatasetError: a named topic that the bag lacks or whose type is not the sensor's.
    """
    by_name = {t.topic: t for t in topics}
    listing = ", ".join(f"{t.topic} ({t.msgtype})" for t in topics) or "no topics"

    def require(topic: str, sensor: str, types: tuple[str, ...]) -> None:
        if topic not in by_name:
            raise DatasetError(
                bag, f"no topic {topic!r} (requested for {sensor}); the bag has {listing}"
            )
        if by_name[topic].msgtype not in types:
            raise DatasetError(
                bag,
                f"topic {topic!r} (requested for {sensor}) is {by_name[topic].msgtype}, "
                f"expected {' or '.join(types)}",
            )

    def of_types(types: tuple[str, ...]) -> list[TopicInfo]:
        return sorted((t for t in topics if t.msgtype in types), key=lambda t: t.topic)

    sel = TopicSelection(explicit_cameras=frozenset(options.cameras))
    auto = options.auto_select
    if options.imu is not None:
        require(options.imu, "imu0", IMU_TYPES)
        sel.imu = options.imu
    elif auto and (imus := of_types(IMU_TYPES)):
        best = min(imus, key=lambda t: (-t.count, t.topic))
        sel.imu = best.topic
        if len(imus) > 1:
            others = ", ".join(t.topic for t in imus if t is not best)
            sel.warnings.append(f"several IMU topics: using {best.topic}, not {others}")
    for name, topic in options.lasers.items():
        require(topic, name, LASER_TYPES)
    sel.lasers = dict(options.lasers)
    if auto and not options.lasers:
        sel.lasers = {f"scan{i}": t.topic for i, t in enumerate(of_types(LASER_TYPES))}
    for name, topic in options.cameras.items():
        require(topic, name, IMAGE_TYPES)
    sel.cameras = dict(options.cameras)
    if auto and not options.cameras:
        images = of_types(IMAGE_TYPES)
        raw = {t.topic for t in images}
        kept = [
            t
            for t in images
            if not (t.topic.endswith("/compressed") and t.topic.removesuffix("/compressed") in raw)
        ]
        sel.cameras = {f"cam{i}": t.topic for i, t in enumerate(kept)}
    for name, topic in options.camera_info.items():
        require(topic, f"{name} camera_info", CAMERA_INFO_TYPES)
        if name not in sel.cameras:
            raise DatasetError(bag, f"camera_info given for {name}, which has no image topic")
    sel.camera_info = dict(options.camera_info)
    infos = of_types(CAMERA_INFO_TYPES)
    for name, topic in sel.cameras.items():
        if name in sel.camera_info or not auto:
            continue
        same_ns = [i for i in infos if _namespace(i.topic) == _namespace(topic)]
        if len(same_ns) == 1:
            sel.camera_info[name] = same_ns[0].topic
        elif len(sel.cameras) == 1 and len(infos) == 1:
            sel.camera_info[name] = infos[0].topic
    return sel

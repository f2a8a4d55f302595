"""Sensor configurations as read from ``sensor.yaml`` (SPEC section 4).

Pydantic models, frozen, so that a missing key or a wrong type becomes one
clear error naming the file and the key, and so that a configuration can be
hashed into a stage's cache key.  Field names are those of Kalibr and EuRoC.
Unknown keys (``sensor_type``, ``comment``) are ignored, as EuRoC files carry
them.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, Literal, TypeVar

import numpy as np
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.geometry import is_rigid
from hybridnav.datasets.yamlio import load_yaml, matrix_from_yaml, matrix_to_yaml
from pydantic import (
    BaseModel,
    BeforeValidator,
    ConfigDict,
    Field,
    PlainSerializer,
    ValidationError,
    field_validator,
    model_validator,
)


def _parse_pose(value: Any) -> np.ndarray:
    T = value.astype(float) if isinstance(value, np.ndarray) else matrix_from_yaml(value, (4, 4))
    if not is_rigid(T, tol=1e-4):
        raise ValueError("not a rigid transform (rotation not orthonormal or last row not 0 0 0 1)")
    T.setflags(write=False)
    return T


Pose = Annotated[
    np.ndarray,
    BeforeValidator(_parse_pose),
    PlainSerializer(matrix_to_yaml, return_type=dict),
]
"""A 4x4 rigid transform read from (and written as) an opencv-matrix mapping."""

PositiveFloat = Annotated[float, Field(gt=0.0, allow_inf_nan=False)]
NonNegativeFloat = Annotated[float, Field(ge=0.0, allow_inf_nan=False)]
FiniteFloat = Annotated[float, Field(allow_inf_nan=False)]


class _SensorModel(BaseModel):
    """Base of the sensor configs: frozen, and compared and hashed by value.

    pydantic compares fields with ``==``, which is ambiguous for the numpy
    ``T_BS``; comparing the JSON form instead makes ``cfg_a == cfg_b`` and
    ``hash(cfg)`` work as for any other frozen model.
    """

    model_config = ConfigDict(frozen=True, extra="ignore", arbitrary_types_allowed=True)

    def __eq__(self, other: object) -> bool:
        if type(self) is not type(other):
            return NotImplemented
        assert isinstance(other, BaseModel)
        return self.model_dump(mode="json") == other.model_dump(mode="json")

    def __hash__(self) -> int:
        return hash(self.model_dump_json())


class CameraConfig(_SensorModel):
    """A pinhole camera: OpenCV intrinsics and distortion, placed on the body by ``T_BS``."""

    camera_model: Literal["pinhole"] = "pinhole"
    resolution: tuple[int, int]
    """Image width and height in pixels."""
    intrinsics: tuple[PositiveFloat, PositiveFloat, FiniteFloat, FiniteFloat]
    """``fx, fy, cx, cy`` in pixels."""
    distortion_model: Literal["radtan", "equidistant", "none"] = "none"
    distortion_coefficients: tuple[FiniteFloat, ...] = ()
    """radtan: ``k1 k2 p1 p2 [k3]`` (OpenCV order); equidistant: ``k1 k2 k3 k4``."""
    rate_hz: PositiveFloat
    T_BS: Pose = Field(default_factory=lambda: np.eye(4))

    @model_validator(mode="after")
    def _check_distortion(self) -> CameraConfig:
        n = len(self.distortion_coefficients)
        allowed = {"radtan": (4, 5, 8), "equidistant": (4,), "none": (0,)}[self.distortion_model]
        if n not in allowed and not (
            self.distortion_model == "none" and not any(self.distortion_coefficients)
        ):
            raise ValueError(
                f"distortion_model {self.distortion_model} takes "
                f"{' or '.join(map(str, allowed))} coefficients, got {n}"
            )
        if min(self.resolution) <= 0:
            raise ValueError("resolution must be positive")
        return self

    @property
    def K(self) -> np.ndarray:
        """The 3x3 camera matrix."""
        fx, fy, cx, cy = self.intrinsics
        return np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])

    @property
    def dist(self) -> np.ndarray:
        """Distortion coefficients as OpenCV expects them (empty for ``none``)."""
        if self.distortion_model == "none":
            return np.zeros(0)
        return np.asarray(self.distortion_coefficients, dtype=float)


class LaserConfig(_SensorModel):
    """A 2D laser rangefinder in the ROS ``LaserScan`` convention (SPEC section 2)."""

    angle_min: FiniteFloat
    angle_increment: FiniteFloat
    num_beams: Annotated[int, Field(gt=0)]
    range_min: NonNegativeFloat
    range_max: PositiveFloat
    time_increment: NonNegativeFloat = 0.0
    """Seconds between consecutive beams of one scan (0 when unknown)."""
    rate_hz: PositiveFloat
    range_sigma: NonNegativeFloat = 0.01
    """One-sigma range noise in metres."""
    T_BS: Pose | None = None
    """Nominal mounting; in a calibration session only a starting guess, never the answer."""

    @field_validator("angle_increment")
    @classmethod
    def _nonzero_increment(cls, v: float) -> float:
        if v == 0.0:
            raise ValueError("angle_increment must not be zero")
        return v

    @model_validator(mode="after")
    def _check_limits(self) -> LaserConfig:
        if self.range_max <= self.range_min:
            raise ValueError("range_max must be larger than range_min")
        return self

    @property
    def angles(self) -> np.ndarray:
        """Beam angles ``θ_i = angle_min + i·angle_increment`` in radians."""
        return self.angle_min + self.angle_increment * np.arange(self.num_beams)


class ImuConfig(_SensorModel):
    """An IMU with Kalibr noise parameters (continuous-time densities)."""

    gyroscope_noise_density: NonNegativeFloat
    """rad/s/√Hz."""
    gyroscope_random_walk: NonNegativeFloat
    """rad/s²/√Hz."""
    accelerometer_noise_density: NonNegativeFloat
    """m/s²/√Hz."""
    accelerometer_random_walk: NonNegativeFloat
    """m/s³/√Hz."""
    rate_hz: PositiveFloat
    T_BS: Pose = Field(default_factory=lambda: np.eye(4))


ModelT = TypeVar("ModelT", bound=BaseModel)


def validation_problem(exc: ValidationError) -> tuple[str, str]:
    """The first error of a pydantic ``ValidationError`` as (key path, problem)."""
    err = exc.errors()[0]
    key = ".".join(str(p) for p in err["loc"]) or "(top level)"
    msg = err["msg"]
    if err["type"] == "missing":
        return key, "required key is missing"
    return key, f"{msg} (got {err.get('input')!r})" if err["type"] != "value_error" else msg


def parse_model(cls: type[ModelT], data: Any, path: Path | str) -> ModelT:
    """Validate ``data`` as ``cls``; a failure becomes a ``DatasetError`` naming the key."""
    if not isinstance(data, dict):
        raise DatasetError(path, f"expected a mapping of keys, got {type(data).__name__}")
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        key, problem = validation_problem(exc)
        raise DatasetError(path, problem, f"key '{key}'") from exc


def load_sensor_config(path: Path | str, cls: type[ModelT]) -> ModelT:
    """Read a ``sensor.yaml`` as the model ``cls`` (CameraConfig, LaserConfig, ImuConfig)."""
    return parse_model(cls, load_yaml(path), path)


def sensor_config_to_yaml(config: BaseModel, sensor_type: str) -> dict[str, Any]:
    """The ``sensor.yaml`` mapping of a config, EuRoC style (``sensor_type`` first)."""
    data = config.model_dump(mode="json", exclude_none=True)
    for key, value in list(data.items()):
        if isinstance(value, tuple):
            data[key] = list(value)
    return {"sensor_type": sensor_type, **data}

"""Turn command-line options into a ``CalibrationSimConfig``, with one clear line per mistake.

Kept apart from the CLI so that the same checks serve library callers: an
unknown stand, a stand file that is not a valid stand, a negative count or
sigma all become a ``ConfigError`` naming the option (or the file and key).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

from hybridnav.datasets.errors import ConfigError, DatasetError
from hybridnav.datasets.sensors import validation_problem
from hybridnav.datasets.simulate.calibration_config import (
    CalibrationSimConfig,
    NoiseModel,
    check_stand_fits,
    session_sensors,
)
from hybridnav.datasets.simulate.laser_model import LaserModel
from hybridnav.datasets.stands import STAND_TYPES, Stand
from hybridnav.datasets.yamlio import load_yaml
from pydantic import TypeAdapter, ValidationError

DEFAULT_STAND = "morozov2024"
_NOISE_FIELDS = set(NoiseModel.model_fields)
_LASER_FIELDS = set(LaserModel.model_fields)
_OPTION_NAMES = {
    "blur_sigma": "--blur",
    "divergence_increments": "--beam-divergence",
    "reflectance_bias_m": "--reflectance-bias",
    "incidence_bias_m": "--incidence-bias",
    "range_noise_per_m": "--range-noise-growth",
}
"""Config fields whose command-line option has another name."""


def stand_from_options(name: str | None, stand_file: Path | None) -> Stand:
    """The stand named by ``--stand``, its parameters overridden by ``--stand-file``.

    The file is a mapping of stand parameters (``b: 0.8``), optionally with
    ``type:``, or a whole ``dataset.yaml``-style document with a ``stand:`` block.
    """
    if name is not None and name not in STAND_TYPES:
        raise ConfigError("--stand", f"unknown stand '{name}' (choose {', '.join(STAND_TYPES)})")
    params: dict[str, Any] = {}
    if stand_file is not None:
        try:
            data = load_yaml(stand_file)
        except DatasetError as exc:
            raise ConfigError(stand_file, exc.problem, exc.record) from exc
        if isinstance(data, dict) and isinstance(data.get("stand"), dict):
            data = data["stand"]
        if not isinstance(data, dict):
            raise ConfigError(stand_file, "expected a mapping of stand parameters")
        params = dict(data)
        file_type = params.get("type")
        if name is not None and file_type is not None and file_type != name:
            raise ConfigError(
                stand_file, f"says type '{file_type}' but --stand is '{name}'", "key 'type'"
            )
    params["type"] = params.get("type") or name or DEFAULT_STAND
    try:
        return TypeAdapter(Stand).validate_python(params)
    except ValidationError as exc:
        key, problem = validation_problem(exc)
        key = key.split(".", 1)[1] if "." in key else key
        if stand_file is None:
            raise ConfigError("--stand", problem) from exc
        raise ConfigError(stand_file, problem, f"key '{key}'") from exc


def config_from_options(
    stand: Stand, stand_source: str = "--stand", **options: Any
) -> CalibrationSimConfig:
    """Validate the options (CLI names with ``_``) and check that the stand fits the camera.

    Noise options (``pixel_noise``, ``blur_sigma``, ``range_sigma``) go into
    ``CalibrationSimConfig.noise``, laser-model options (``edge_response``,
    ``angle_jitter`` ...) into ``CalibrationSimConfig.laser``.
    """
    noise = {k: options.pop(k) for k in list(options) if k in _NOISE_FIELDS}
    laser = {k: options.pop(k) for k in list(options) if k in _LASER_FIELDS}
    try:
        config = CalibrationSimConfig(
            stand=stand, noise=NoiseModel(**noise), laser=LaserModel(**laser), **options
        )
    except ValidationError as exc:
        key, problem = validation_problem(exc)
        field = key.split(".")[-1]
        option = _OPTION_NAMES.get(field, "--" + field.replace("_", "-"))
        raise ConfigError(option, problem) from exc
    camera, _ = session_sensors(config)
    check_stand_fits(config.stand, camera, config, stand_source)
    return config

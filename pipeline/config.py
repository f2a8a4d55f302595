"""The run config: one section per stage, each that stage's own pydantic model.

A config file (YAML, or TOML by its ``.toml`` suffix) has the stage names as
top-level keys; every key is checked, and an unknown key anywhere is an error
naming the file, the line (YAML) and the dotted key, so that a typo never
silently falls back to a default.  Sections left out take their defaults.
The effective config (every section, defaults filled in) is what the runner
saves as ``OUT/<dataset>/config.yaml`` and what the cache keys hash.
"""

from __future__ import annotations

import tomllib
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import yaml
from hybridnav.datasets.errors import ConfigError, DatasetError
from hybridnav.datasets.sensors import validation_problem
from hybridnav.datasets.yamlio import load_yaml, read_text_limited
from hybridnav.stages.contract import Stage
from pydantic import BaseModel, ConfigDict, Field, ValidationError, create_model

YAML_SUFFIXES = (".yaml", ".yml")
TOML_SUFFIXES = (".toml",)


class RunConfig(BaseModel):
    """Base of the run config model that ``run_config_model`` builds from the stages."""

    model_config = ConfigDict(frozen=True, extra="forbid")

    def section(self, stage: str) -> BaseModel:
        """The config section of ``stage``."""
        return getattr(self, stage)


def run_config_model(stages: Mapping[str, Stage]) -> type[RunConfig]:
    """A ``RunConfig`` subclass with one field per stage, typed by the stage's config model."""
    fields: dict[str, Any] = {
        name: (
            stage.config_model,
            Field(default_factory=stage.config_model, description=f"config of stage {name}"),
        )
        for name, stage in stages.items()
    }
    return create_model("RunConfig", __base__=RunConfig, **fields)


def read_config_file(path: Path) -> dict[str, Any]:
    """The raw mapping of a YAML or TOML config file (never executes anything: safe loaders)."""
    if not path.is_file():
        raise ConfigError(path, "config file not found")
    suffix = path.suffix.lower()
    if suffix in TOML_SUFFIXES:
        try:
            data: Any = tomllib.loads(read_text_limited(path))
        except DatasetError as exc:
            raise ConfigError(path, exc.problem, exc.record) from exc
        except tomllib.TOMLDecodeError as exc:
            raise ConfigError(path, f"invalid TOML: {exc}") from exc
    elif suffix in YAML_SUFFIXES:
        try:
            data = load_yaml(path)
        except DatasetError as exc:
            raise ConfigError(path, exc.problem, exc.record) from exc
    else:
        raise ConfigError(path, f"unknown config format {suffix!r}: use .yaml, .yml or .toml")
    if data is None:
        return {}
    if not isinstance(data, dict):
        raise ConfigError(path, f"expected a mapping of stage names, got {type(data).__name__}")
    return data


def _known_keys(model: type[BaseModel], loc: tuple[Any, ...]) -> list[str] | None:
    """Field names of the (nested) model that ``loc`` points into, when it is a model."""
    for part in loc:
        field = model.model_fields.get(str(part))
        annotation = field.annotation if field is not None else None
        if not (isinstance(annotation, type) and issubclass(annotation, BaseModel)):
            return None
        model = annotation
    return list(model.model_fields)


def _yaml_line(path: Path, loc: tuple[Any, ...]) -> int | None:
    """1-based line of the key at ``loc`` in a YAML file, when it can be found."""
    try:
        node = yaml.compose(path.read_text(encoding="utf-8"), Loader=yaml.SafeLoader)
    except yaml.YAMLError:
        return None
    line = None
    for part in loc:
        if not isinstance(node, yaml.MappingNode):
            break
        for key, value in node.value:
            if key.value == str(part):
                line, node = key.start_mark.line + 1, value
                break
        else:
            break
    return line


def _where(source: Path | None, loc: tuple[Any, ...]) -> tuple[Path, str]:
    """The file and ``line N, key 'a.b'`` of a problem at ``loc``."""
    where = f"key '{'.'.join(str(p) for p in loc)}'"
    if source is not None and source.suffix.lower() in YAML_SUFFIXES:
        line = _yaml_line(source, loc)
        where = f"line {line}, {where}" if line is not None else where
    return (source if source is not None else Path("(config)")), where


def check_sections(data: Mapping[str, Any], stages: Sequence[str], source: Path | None) -> None:
    """Reject a top-level key that is not a registered stage (before loading any stage)."""
    for key in data:
        if key not in stages:
            path, where = _where(source, (key,))
            raise ConfigError(path, f"unknown key (known keys: {', '.join(stages)})", where)


def parse_run_config(
    data: Mapping[str, Any], model: type[RunConfig], source: Path | None = None
) -> RunConfig:
    """Validate a raw mapping as ``model``; the first problem becomes a ``ConfigError``."""
    cleaned = {k: ({} if v is None else v) for k, v in data.items()}
    try:
        return model.model_validate(cleaned)
    except ValidationError as exc:
        err = exc.errors()[0]
        loc = tuple(err["loc"])
        if err["type"] == "extra_forbidden":
            known = _known_keys(model, loc[:-1])
            problem = "unknown key" + (f" (known keys: {', '.join(known)})" if known else "")
        else:
            problem = validation_problem(exc)[1]
        more = len(exc.errors()) - 1
        if more:
            problem += f" (and {more} more problem{'s' if more > 1 else ''})"
        path, where = _where(source, loc)
        raise ConfigError(path, problem, where) from exc


def _anchor(value: Any, base: Path) -> Any:
    """``value`` with every relative ``Path`` in it made relative to ``base``."""
    if isinstance(value, Path):
        return value if value.is_absolute() else (base / value).resolve()
    if isinstance(value, dict):
        return {k: _anchor(v, base) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return type(value)(_anchor(v, base) for v in value)
    return value


def load_run_config(path: Path | None, model: type[RunConfig]) -> RunConfig:
    """The run config of a file (or all defaults when ``path`` is ``None``).

    Relative paths inside the file (``Path`` fields) are taken relative to the
    file's folder, as users of Kalibr and ROS launch files expect, not to the
    current directory.
    """
    if path is None:
        return parse_run_config({}, model)
    config = parse_run_config(read_config_file(path), model, path)
    return model.model_validate(_anchor(config.model_dump(), path.resolve().parent))


def config_to_yaml(config: RunConfig) -> str:
    """The effective config as YAML, sections in run order (what ``config.yaml`` holds)."""
    return yaml.safe_dump(config.model_dump(mode="json"), sort_keys=False)

"""YAML: safe loading, opencv matrices, sensor.yaml round trips and precise errors."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.geometry import make_T, so3_exp
from hybridnav.datasets.sensors import (
    CameraConfig,
    ImuConfig,
    LaserConfig,
    load_sensor_config,
    sensor_config_to_yaml,
)
from hybridnav.datasets.yamlio import dump_yaml, load_yaml, matrix_from_yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

finite = st.floats(-1e6, 1e6, allow_nan=False, allow_infinity=False)
positive = st.floats(1e-6, 1e6, allow_nan=False, allow_infinity=False)
nonneg = st.floats(0.0, 1e3, allow_nan=False, allow_infinity=False)


@st.composite
def poses(draw) -> np.ndarray:
    w = draw(st.lists(st.floats(-3.0, 3.0), min_size=3, max_size=3))
    t = draw(st.lists(finite, min_size=3, max_size=3))
    return make_T(so3_exp(w), t)


@st.composite
def laser_configs(draw) -> LaserConfig:
    r_min = draw(nonneg)
    return LaserConfig(
        angle_min=draw(st.floats(-3.2, 3.2)),
        angle_increment=draw(st.floats(1e-5, 0.1)),
        num_beams=draw(st.integers(1, 5000)),
        range_min=r_min,
        range_max=r_min + draw(positive),
        time_increment=draw(nonneg),
        rate_hz=draw(positive),
        range_sigma=draw(nonneg),
        T_BS=draw(st.none() | poses()),
    )


@st.composite
def camera_configs(draw) -> CameraConfig:
    model = draw(st.sampled_from(["radtan", "equidistant", "none"]))
    n = {"radtan": draw(st.sampled_from([4, 5, 8])), "equidistant": 4, "none": 0}[model]
    return CameraConfig(
        resolution=(draw(st.integers(1, 8000)), draw(st.integers(1, 8000))),
        intrinsics=(draw(positive), draw(positive), draw(finite), draw(finite)),
        distortion_model=model,
        distortion_coefficients=tuple(draw(st.lists(finite, min_size=n, max_size=n))),
        rate_hz=draw(positive),
        T_BS=draw(poses()),
    )


@st.composite
def imu_configs(draw) -> ImuConfig:
    return ImuConfig(
        gyroscope_noise_density=draw(nonneg),
        gyroscope_random_walk=draw(nonneg),
        accelerometer_noise_density=draw(nonneg),
        accelerometer_random_walk=draw(nonneg),
        rate_hz=draw(positive),
        T_BS=draw(poses()),
    )


configs = st.one_of(
    laser_configs().map(lambda c: (c, "laser")),
    camera_configs().map(lambda c: (c, "camera")),
    imu_configs().map(lambda c: (c, "imu")),
)

SETTINGS = settings(
    max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)


@SETTINGS
@given(item=configs)
def test_random_sensor_yaml_round_trips(tmp_path: Path, item) -> None:
    config, kind = item
    path = tmp_path / "sensor.yaml"
    dump_yaml(path, sensor_config_to_yaml(config, kind))
    again = load_sensor_config(path, type(config))
    assert again == config


@settings(
    max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    item=configs,
    cut=st.integers(0, 10**6),
    edit=st.sampled_from(["truncate", "insert", "delete", "replace"]),
    junk=st.binary(min_size=1, max_size=6)
    | st.sampled_from([b": [", b"!!python/object:os.system", b"\t", b"- ", b"2001-02-30", b"*x"]),
)
def test_random_corruptions_give_dataset_error_only(tmp_path: Path, item, cut, edit, junk) -> None:
    config, kind = item
    path = tmp_path / "sensor.yaml"
    dump_yaml(path, sensor_config_to_yaml(config, kind))
    raw = path.read_bytes()
    i = cut % len(raw)
    raw = {
        "truncate": raw[:i],
        "insert": raw[:i] + junk + raw[i:],
        "delete": raw[:i] + raw[i + len(junk) :],
        "replace": raw[:i] + junk + raw[i + len(junk) :],
    }[edit]
    path.write_bytes(raw)
    try:
        load_sensor_config(path, type(config))
    except DatasetError as exc:
        assert exc.path == path and exc.problem


def test_unsafe_tags_refused(tmp_path: Path) -> None:
    path = tmp_path / "evil.yaml"
    path.write_text("a: !!python/object/apply:os.system ['true']\n")
    with pytest.raises(DatasetError, match="invalid YAML"):
        load_yaml(path)


def test_opencv_filestorage_matrix(tmp_path: Path) -> None:
    path = tmp_path / "cv.yaml"
    path.write_text(
        "%YAML:1.0\n---\nK: !!opencv-matrix\n   rows: 2\n   cols: 2\n   dt: d\n"
        "   data: [ 1., 2., 3., 4. ]\n"
    )
    K = matrix_from_yaml(load_yaml(path)["K"], (2, 2))
    np.testing.assert_array_equal(K, [[1, 2], [3, 4]])


def test_nested_list_matrix_and_shape_errors() -> None:
    np.testing.assert_array_equal(matrix_from_yaml([[1, 0], [0, 1]]), np.eye(2))
    with pytest.raises(ValueError, match="expected a 4x4"):
        matrix_from_yaml({"rows": 2, "cols": 2, "data": [1, 2, 3, 4]}, (4, 4))
    with pytest.raises(ValueError, match="has 3 numbers"):
        matrix_from_yaml({"rows": 2, "cols": 2, "data": [1, 2, 3]})
    with pytest.raises(ValueError, match="NaN"):
        matrix_from_yaml({"rows": 1, "cols": 1, "data": [float("nan")]})


@pytest.mark.parametrize(
    ("edit", "record", "problem"),
    [
        (lambda d: d.pop("range_max"), "key 'range_max'", "required key is missing"),
        (lambda d: d.update(num_beams="many"), "key 'num_beams'", "valid integer"),
        (lambda d: d.update(angle_increment=0.0), "key 'angle_increment'", "must not be zero"),
        (lambda d: d.update(range_max=0.01), "key '(top level)'", "larger than range_min"),
        (
            lambda d: d.update(T_BS={"rows": 4, "cols": 4, "data": [2.0] * 16}),
            "key 'T_BS'",
            "not a rigid transform",
        ),
    ],
)
def test_sensor_yaml_errors_name_key(tmp_path: Path, configs: dict, edit, record, problem) -> None:
    data = sensor_config_to_yaml(configs["laser"], "laser")
    edit(data)
    path = tmp_path / "sensor.yaml"
    dump_yaml(path, data)
    with pytest.raises(DatasetError) as info:
        load_sensor_config(path, LaserConfig)
    assert info.value.path == path and info.value.record == record
    assert problem in info.value.problem


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        ("rate_hz: 2001-02-30\n", "invalid YAML value"),
        ("a: " + "[" * 5000 + "\n", "invalid YAML"),
        ("a: [1, 2\n", "invalid YAML"),
    ],
)
def test_yaml_failures_are_dataset_errors(tmp_path: Path, text: str, problem: str) -> None:
    path = tmp_path / "x.yaml"
    path.write_text(text)
    with pytest.raises(DatasetError, match=problem):
        load_yaml(path)


def test_not_utf8(tmp_path: Path) -> None:
    path = tmp_path / "x.yaml"
    path.write_bytes(b"a: \xff\xfe\n")
    with pytest.raises(DatasetError, match="not UTF-8"):
        load_yaml(path)

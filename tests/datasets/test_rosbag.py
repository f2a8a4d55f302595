"""ROS 1, ROS 2 (sqlite3) and MCAP bags written here with rosbags' writers, then read back."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hybridnav.datasets.bag_writer import BagWriter, export_bag
from hybridnav.datasets.errors import ConfigError, DatasetError
from hybridnav.datasets.inspect import inspect_dataset
from hybridnav.datasets.native import open_native
from hybridnav.datasets.open import dataset_format, open_dataset
from hybridnav.datasets.records import LaserScan
from hybridnav.datasets.topics import BagOptions, ImuNoise

STORAGES = ["rosbag1", "sqlite3", "mcap"]
CAMERAS = {  # topic -> (encoding, image channels, dtype)
    "/a/image_raw": "mono8",
    "/b/image_raw": "mono16",
    "/c/image_raw": "bgr8",
    "/d/image_raw": "rgb8",
    "/e/image_raw/compressed": "png",
}
N_IMU, N_SCAN, N_CAM = 100, 20, 4


def _images(rng: np.random.Generator, encoding: str) -> np.ndarray:
    if encoding == "mono16":
        return rng.integers(0, 65536, size=(12, 16), dtype=np.uint16)
    if encoding in ("bgr8", "rgb8", "png"):
        return rng.integers(0, 256, size=(12, 16, 3), dtype=np.uint8)
    return rng.integers(0, 256, size=(12, 16), dtype=np.uint8)


def _multi_echo(w: BagWriter, t: int, echoes: list[list[float]]) -> None:
    echo = "sensor_msgs/msg/LaserEcho"
    msg = w.message(
        "sensor_msgs/msg/MultiEchoLaserScan",
        header=w.header(t, "vertical_laser"),
        angle_min=-1.0, angle_max=1.0, angle_increment=0.5, time_increment=1e-4,
        scan_time=0.025, range_min=0.2, range_max=40.0,
        ranges=[w.message(echo, echoes=np.array(e, np.float32)) for e in echoes],
        intensities=[w.message(echo, echoes=np.array(e, np.float32) * 10) for e in echoes],
    )  # fmt: skip
    w.write("/multi", "sensor_msgs/msg/MultiEchoLaserScan", msg, t)


def write_sample_bag(path: Path, storage: str, configs: dict) -> dict:
    """Every supported message type, with the values written kept for comparison."""
    rng = np.random.default_rng(11)
    t0 = configs["t0"]
    truth: dict = {"imu": [], "scan": [], "images": {t: [] for t in CAMERAS}}
    cam_cfg = configs["camera"].model_copy(update={"resolution": (16, 12)})
    with BagWriter(path, storage) as w:
        for topic in CAMERAS:
            ns = topic.removesuffix("/compressed").rsplit("/", 1)[0]
            w.camera_info(f"{ns}/camera_info", t0, cam_cfg, ns.strip("/"))
        for k in range(N_IMU):
            t = t0 + k * 5_000_000 + 1
            g, a = rng.normal(size=3), rng.normal(size=3) + np.array([0, 0, 9.8])
            w.imu("/imu", t, g, a, "imu_link")
            truth["imu"].append((t, g, a))
            if k % 5 == 0:
                ranges = rng.uniform(0.5, 20, 81).astype(np.float32)
                ranges[:3] = [np.nan, 0.05, 35.0]  # no return, below and above the limits
                scan = LaserScan(t + 2, ranges, -2.0, 0.05, 1e-4, ranges * 3)
                w.scan("/scan", scan, 0.1, 30.0, "laser_link")
                truth["scan"].append(scan)
                _multi_echo(w, t + 3, [[1.5, 2.0], [], [3.0], [0.1], [41.0, 5.0]])
            if k % 25 == 0:
                for topic, enc in CAMERAS.items():
                    image = _images(rng, enc)
                    if enc == "png":
                        w.compressed_image(topic, t + 4, image, "cam")
                    else:
                        bgr = image
                        w.image(topic, t + 4, bgr, enc, "cam")
                    truth["images"][topic].append(image)
    return truth


@pytest.fixture(scope="module", params=STORAGES)
def sample_bag(request, tmp_path_factory, configs) -> tuple[Path, str, dict]:
    storage = request.param
    root = tmp_path_factory.mktemp(storage)
    path = root / ("sample.bag" if storage == "rosbag1" else "sample")
    return path, storage, write_sample_bag(path, storage, configs)


def test_format_detection(sample_bag) -> None:
    path, storage, _ = sample_bag
    assert (
        dataset_format(path)
        == {"rosbag1": "rosbag1", "sqlite3": "rosbag2", "mcap": "rosbag2"}[storage]
    )


def test_topics_chosen_by_the_rule(sample_bag) -> None:
    path, _, _ = sample_bag
    ds = open_dataset(path)
    assert ds.sensors == ["cam0", "cam1", "cam2", "cam3", "cam4", "scan0", "scan1", "imu0"]
    assert ds.sources["scan0"] == f"{path}:/multi" and ds.sources["scan1"] == f"{path}:/scan"
    assert ds.sources["cam4"] == f"{path}:/e/image_raw/compressed"
    assert ds.record_counts == {**{f"cam{i}": N_CAM for i in range(5)}, "scan0": N_SCAN,
                                "scan1": N_SCAN, "imu0": N_IMU}  # fmt: skip
    assert ds.name == "sample" and ds.info.kind == "navigation"


def test_imu_values_exact(sample_bag) -> None:
    path, _, truth = sample_bag
    samples = list(open_dataset(path).imu_samples())
    assert [s.t_ns for s in samples] == [t for t, _, _ in truth["imu"]]
    np.testing.assert_array_equal(
        np.array([s.gyro for s in samples]), [g for _, g, _ in truth["imu"]]
    )
    np.testing.assert_array_equal(
        np.array([s.accel for s in samples]), [a for _, _, a in truth["imu"]]
    )


def test_laser_scan(sample_bag) -> None:
    path, _, truth = sample_bag
    ds = open_dataset(path, BagOptions(lasers={"scan0": "/scan"}))
    cfg = ds.lasers["scan0"]
    assert (cfg.num_beams, cfg.angle_min, cfg.range_max) == (81, -2.0, 30.0)
    assert cfg.range_min == pytest.approx(0.1)  # float32 in the message
    assert cfg.time_increment == pytest.approx(1e-4)
    scans = list(ds.scans())
    assert [s.t_ns for s in scans] == [s.t_ns for s in truth["scan"]]
    first = scans[0]
    assert np.isnan(first.ranges[:3]).all()
    np.testing.assert_array_equal(first.ranges[3:], truth["scan"][0].ranges[3:])
    np.testing.assert_allclose(first.intensities, truth["scan"][0].intensities)


def test_multi_echo_first_echo(sample_bag) -> None:
    path, _, _ = sample_bag
    ds = open_dataset(path, BagOptions(lasers={"scan0": "/multi"}))
    scan = next(ds.scans())
    assert ds.lasers["scan0"].num_beams == 5
    np.testing.assert_array_equal(scan.ranges[[0, 2]], [1.5, 3.0])
    assert np.isnan(scan.ranges[1])  # no echo
    assert np.isnan(scan.ranges[3]) and np.isnan(scan.ranges[4])  # below min, beyond max
    assert scan.intensities[0] == pytest.approx(15.0)


def test_images_every_encoding(sample_bag) -> None:
    path, _, truth = sample_bag
    ds = open_dataset(path)
    for i, topic in enumerate(CAMERAS):
        frames = list(ds.frames(f"cam{i}"))
        assert len(frames) == N_CAM
        for frame, expected in zip(frames, truth["images"][topic], strict=True):
            image = frame.image()
            assert image.dtype == expected.dtype
            np.testing.assert_array_equal(image, expected)
        assert frames[2].source == f"{path}:topic {topic} message 2"


def test_camera_info_to_config(sample_bag, configs: dict) -> None:
    path, _, _ = sample_bag
    cam = open_dataset(path).cameras["cam2"]
    expected = configs["camera"]
    assert cam.resolution == (16, 12)
    assert cam.intrinsics == expected.intrinsics
    assert cam.distortion_model == "radtan"
    assert cam.distortion_coefficients == expected.distortion_coefficients


def test_merged_stream_in_time_order(sample_bag) -> None:
    path, _, _ = sample_bag
    t = [r.t_ns for r in open_dataset(path).stream()]
    assert len(t) == N_IMU + 2 * N_SCAN + 5 * N_CAM
    assert t == sorted(t)


def test_mcap_file_opened_directly(tmp_path: Path, configs: dict) -> None:
    path = tmp_path / "m"
    _small_bag(path, "mcap", configs["t0"], [0, 10, 20])
    mcap = next(path.glob("*.mcap"))
    ds = open_dataset(mcap)
    assert ds.source_format == "mcap" and ds.name == mcap.stem
    assert len(list(ds.imu_samples())) == 3


def test_inspect_bag(sample_bag) -> None:
    path, _, _ = sample_bag
    report = inspect_dataset(open_dataset(path))
    imu = next(s for s in report.sensors if s.name == "imu0")
    assert imu.records == N_IMU and imu.rate_hz == pytest.approx(200.0)
    scan = next(s for s in report.sensors if s.name == "scan1")
    assert scan.no_return_beams == 3 * N_SCAN and scan.beams == 81
    assert any("IMU noise not given" in p.problem for p in report.problems)


def _small_bag(path: Path, storage: str, t0: int, stamps: list[int], **extra) -> None:
    """IMU (and scan) messages with the given header stamps, at increasing bag times."""
    with BagWriter(path, storage) as w:
        for k, t in enumerate(stamps):
            g = np.array([np.nan if k == extra.get("nan_at") else 0.0, 0.0, 0.0])
            t_bag = t0 + 1000 * k
            w.imu("/imu", t0 + t, g, np.array([0, 0, 9.8]), "imu_link", t_bag_ns=t_bag)
            if extra.get("scans"):
                n = 9 if k == extra.get("short_scan_at") else 10
                scan = LaserScan(t0 + t + 1, np.ones(n, np.float32), -1.0, 0.2)
                w.scan("/laser", scan, 0.1, 5.0, "laser", t_bag_ns=t_bag)


def test_skips_out_of_order_nan_and_beam_count(tmp_path: Path, configs: dict) -> None:
    path = tmp_path / "s.bag"
    stamps = [0, 10, 20, 15, 20, 30, 40]
    _small_bag(path, "rosbag1", configs["t0"], stamps, nan_at=5, scans=True, short_scan_at=6)
    ds = open_dataset(path, BagOptions(imu_noise=ImuNoise()))
    assert [s.t_ns - configs["t0"] for s in ds.imu_samples()] == [0, 10, 20, 40]
    assert len(list(ds.scans())) == 4
    problems = {(s.sensor, s.record, s.problem.split(" (")[0]) for s in ds.skips}
    assert ("imu0", "topic /imu message 3", "stamp before the previous message") in problems
    assert ("imu0", "topic /imu message 4", "duplicate stamp") in problems
    assert ("imu0", "topic /imu message 5", "NaN or inf in IMU sample") in problems
    assert ("scan0", "topic /laser message 6", "9 beams, the topic's first scan has 10") in problems
    assert ds.warnings == ["no extrinsics for scan0 (/laser): T_BS unknown"]
    list(ds.imu_samples())
    assert len(ds.skips) == 6  # 3 IMU + 3 scan skips; streaming again does not count twice


def test_use_bag_time(tmp_path: Path, configs: dict) -> None:
    path = tmp_path / "b"
    with BagWriter(path, "mcap") as w:
        for k in range(3):
            msg = w.message(
                "sensor_msgs/msg/Imu",
                header=w.header(0, "imu"),
                orientation=w.message("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0),
                orientation_covariance=np.zeros(9),
                angular_velocity=w.message("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0),
                angular_velocity_covariance=np.zeros(9),
                linear_acceleration=w.message("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=9.8),
                linear_acceleration_covariance=np.zeros(9),
            )
            w.write("/imu", "sensor_msgs/msg/Imu", msg, configs["t0"] + k * 1000)
    assert len(list(open_dataset(path).imu_samples())) == 1  # all header stamps 0
    ds = open_dataset(path, BagOptions(use_bag_time=True))
    assert [s.t_ns for s in ds.imu_samples()] == [configs["t0"] + k * 1000 for k in range(3)]


def test_extrinsics_yaml_by_sensor_and_frame(tmp_path: Path, configs: dict) -> None:
    path = tmp_path / "e.bag"
    _small_bag(path, "rosbag1", configs["t0"], [0, 10], scans=True)
    ext = tmp_path / "extrinsics.yaml"
    ext.write_text(
        "laser:\n  T_BS: {rows: 4, cols: 4, data: [1,0,0,0.5, 0,1,0,0, 0,0,1,0.25, 0,0,0,1]}\n"
        "imu0: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n"
        "cam9: [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]]\n"
    )
    ds = open_dataset(path, BagOptions(extrinsics=ext))
    np.testing.assert_allclose(ds.lasers["scan0"].T_BS[:3, 3], [0.5, 0, 0.25])
    assert any("keys matching no sensor: cam9" in w for w in ds.warnings)
    ext.write_text(
        "scan0: {T_BS: {rows: 4, cols: 4, data: [2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1]}}\n"
    )
    with pytest.raises(ConfigError, match="key 'scan0': not a rigid transform"):
        open_dataset(path, BagOptions(extrinsics=ext))


def test_extrinsics_from_urdf(tmp_path: Path, configs: dict) -> None:
    path = tmp_path / "u.bag"
    _small_bag(path, "rosbag1", configs["t0"], [0, 10], scans=True)
    urdf = tmp_path / "rig.urdf"
    urdf.write_text(
        '<robot name="r"><link name="base"/><link name="imu_link"/><link name="laser"/>'
        '<joint name="j1" type="fixed"><parent link="base"/><child link="imu_link"/>'
        '<origin xyz="0 0 1"/></joint>'
        '<joint name="j2" type="fixed"><parent link="base"/><child link="laser"/>'
        '<origin xyz="1 0 1" rpy="0 0 1.5707963267948966"/></joint></robot>'
    )
    ds = open_dataset(path, BagOptions(extrinsics=urdf))
    T = ds.lasers["scan0"].T_BS
    np.testing.assert_allclose(T[:3, 3], [1, 0, 0], atol=1e-12)
    np.testing.assert_allclose(T[:3, 0], [0, 1, 0], atol=1e-12)
    np.testing.assert_allclose(ds.imus["imu0"].T_BS, np.eye(4), atol=1e-12)
    ds = open_dataset(path, BagOptions(extrinsics=urdf, body_frame="base"))
    np.testing.assert_allclose(ds.imus["imu0"].T_BS[:3, 3], [0, 0, 1])
    with pytest.raises(ConfigError, match="no link named 'nowhere'"):
        open_dataset(path, BagOptions(extrinsics=urdf, frames={"scan0": "nowhere"}))


def test_camera_without_intrinsics(tmp_path: Path, configs: dict) -> None:
    path = tmp_path / "c"
    with BagWriter(path, "sqlite3") as w:
        w.image("/cam/image_raw", configs["t0"], np.zeros((4, 4), np.uint8), "mono8", "cam")
    ds = open_dataset(path)
    assert ds.cameras == {} and any("left out" in w for w in ds.warnings)
    with pytest.raises(DatasetError, match="no intrinsics for cam0"):
        open_dataset(path, BagOptions(cameras={"cam0": "/cam/image_raw"}))


def test_kalibr_camchain_and_imu_yaml(tmp_path: Path, configs: dict) -> None:
    path = tmp_path / "k"
    with BagWriter(path, "mcap") as w:
        w.image("/cam0/image_raw", configs["t0"], np.zeros((4, 6), np.uint8), "mono8", "cam")
        w.imu("/imu0", configs["t0"], np.zeros(3), np.array([0, 0, 9.8]), "imu")
    camchain = tmp_path / "camchain.yaml"
    camchain.write_text(
        "cam0:\n  camera_model: pinhole\n  intrinsics: [400, 401, 3, 2]\n"
        "  distortion_model: equidistant\n  distortion_coeffs: [0.1, 0.01, 0, 0]\n"
        "  resolution: [6, 4]\n  rostopic: /cam0/image_raw\n"
        "  T_cam_imu: [[0,-1,0,0.1],[1,0,0,0],[0,0,1,0],[0,0,0,1]]\n"
    )
    imu_yaml = tmp_path / "imu.yaml"
    imu_yaml.write_text(
        "rostopic: /imu0\nupdate_rate: 200.0\naccelerometer_noise_density: 0.01\n"
        "accelerometer_random_walk: 0.0002\ngyroscope_noise_density: 0.005\n"
        "gyroscope_random_walk: 4.0e-06\n"
    )
    ds = open_dataset(path, BagOptions(camchain=camchain, imu_yaml=imu_yaml, auto_select=False))
    cam = ds.cameras["cam0"]
    assert cam.intrinsics == (400, 401, 3, 2) and cam.distortion_model == "equidistant"
    T_cam_imu = np.array([[0, -1, 0, 0.1], [1, 0, 0, 0], [0, 0, 1, 0], [0, 0, 0, 1]])
    np.testing.assert_allclose(cam.T_BS @ T_cam_imu, np.eye(4), atol=1e-12)
    assert ds.imus["imu0"].accelerometer_noise_density == 0.01
    assert not any("IMU noise" in w for w in ds.warnings)


def test_unsupported_encoding_is_an_error(tmp_path: Path, configs: dict) -> None:
    path = tmp_path / "x"
    cam_cfg = configs["camera"].model_copy(update={"resolution": (4, 4)})
    with BagWriter(path, "sqlite3") as w:
        w.camera_info("/cam/camera_info", configs["t0"], cam_cfg, "cam")
        msg = w.message(
            "sensor_msgs/msg/Image", header=w.header(configs["t0"], "cam"), height=4, width=4,
            encoding="bayer_rggb8", is_bigendian=0, step=4, data=np.zeros(16, np.uint8),
        )  # fmt: skip
        w.write("/cam/image_raw", "sensor_msgs/msg/Image", msg, configs["t0"])
    with pytest.raises(DatasetError, match="unsupported image encoding 'bayer_rggb8'"):
        open_dataset(path)


def test_native_export_read_back(native_template: tuple[Path, dict], tmp_path: Path) -> None:
    native = open_native(native_template[0])
    for storage in STORAGES:
        path = tmp_path / ("x.bag" if storage == "rosbag1" else f"x_{storage}")
        export_bag(native, path, storage)
        bag = open_dataset(path)
        assert bag.sensors == native.sensors
        a, b = list(native.stream()), list(bag.stream())
        assert [(type(r), r.t_ns) for r in a] == [(type(r), r.t_ns) for r in b]
        scans_a = [r for r in a if isinstance(r, LaserScan)]
        scans_b = [r for r in b if isinstance(r, LaserScan)]
        for x, y in zip(scans_a, scans_b, strict=True):
            np.testing.assert_array_equal(x.ranges, y.ranges)
        assert bag.cameras["cam0"].intrinsics == native.cameras["cam0"].intrinsics


def test_ros1_camera_info_upper_case_fields(tmp_path: Path, configs: dict) -> None:
    """ROS 1 spells CameraInfo's matrices K, D; the reader must accept both spellings."""
    path = tmp_path / "r1.bag"
    with BagWriter(path, "rosbag1") as w:
        w.camera_info("/cam/camera_info", configs["t0"], configs["camera"], "cam")
        w.image("/cam/image_raw", configs["t0"], np.zeros((48, 64), np.uint8), "mono8", "cam")
    cam = open_dataset(path).cameras["cam0"]
    assert cam.intrinsics == configs["camera"].intrinsics and cam.resolution == (64, 48)


def test_compressed_jpeg(tmp_path: Path, configs: dict) -> None:
    path = tmp_path / "j"
    image = np.full((8, 8, 3), 120, np.uint8)
    cam_cfg = configs["camera"].model_copy(update={"resolution": (8, 8)})
    with BagWriter(path, "mcap") as w:
        w.camera_info("/cam/camera_info", configs["t0"], cam_cfg, "cam")
        w.compressed_image("/cam/image_raw/compressed", configs["t0"], image, "cam", "jpeg")
    frame = next(open_dataset(path).frames())
    decoded = frame.image()
    assert decoded.shape == (8, 8, 3) and abs(int(decoded.mean()) - 120) <= 2
    assert cv2.imencode(".png", decoded)[0]


def test_unordered_pass_equals_the_streams(sample_bag) -> None:
    path, _, _ = sample_bag
    ds = open_dataset(path)
    grouped: dict[str, list[int]] = {}
    for rec in ds.records_unordered():
        grouped.setdefault(rec.sensor, []).append(rec.t_ns)
    assert grouped == {name: [r.t_ns for r in ds.streams[name]()] for name in ds.sensors}


def test_calibration_session_from_a_bag(calibration_template: Path, tmp_path: Path) -> None:
    native = open_native(calibration_template)
    path = tmp_path / "calib"
    export_bag(native, path, "mcap")
    ds = open_dataset(path, BagOptions(kind="calibration", stand=native.info.stand))
    assert ds.info.kind == "calibration" and ds.info.stand == native.info.stand
    report = inspect_dataset(ds)
    assert report.stand == "morozov2024"
    assert [s.records for s in report.sensors] == [3, 9]

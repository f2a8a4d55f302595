"""Bags beyond the sensor streams: /tf_static extrinsics, NavSatFix as GNSS, bags without
sensor topics, and an explicit camchain against CameraInfo."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from hybridnav.datasets.bag_writer import BagWriter
from hybridnav.datasets.errors import DatasetError
from hybridnav.datasets.geodetic import WGS84_A, WGS84_F, geodetic_to_enu
from hybridnav.datasets.geometry import R_to_quat_wxyz, invert_T, make_T
from hybridnav.datasets.open import open_dataset
from hybridnav.datasets.records import LaserScan
from hybridnav.datasets.topics import BagOptions
from rosbags.typesys import get_types_from_msg
from scipy.spatial.transform import Rotation

STORAGES = ("rosbag1", "mcap")
TF_MSG = "geometry_msgs/TransformStamped[] transforms"


def _bag_path(tmp_path: Path, storage: str, name: str) -> Path:
    return tmp_path / (f"{name}.bag" if storage == "rosbag1" else name)


def _inspect(path: Path, *extra: str) -> subprocess.CompletedProcess:
    return subprocess.run(
        [sys.executable, "-m", "hybridnav.pipeline.cli", "inspect", str(path), *extra],
        capture_output=True,
        text=True,
        timeout=300,
        env={"COLUMNS": "250", "PATH": ""},
    )


def _tf(w: BagWriter, topic: str, t_ns: int, edges: list[tuple[str, str, np.ndarray]]) -> None:
    if "tf2_msgs/msg/TFMessage" not in w.ts.types:  # not in every rosbags type store
        w.ts.register(get_types_from_msg(TF_MSG, "tf2_msgs/msg/TFMessage"))
    transforms = []
    for parent, child, T in edges:
        q = R_to_quat_wxyz(T[:3, :3])
        transforms.append(
            w.message(
                "geometry_msgs/msg/TransformStamped",
                header=w.header(t_ns, parent),
                child_frame_id=child,
                transform=w.message(
                    "geometry_msgs/msg/Transform",
                    translation=w.message(
                        "geometry_msgs/msg/Vector3", x=T[0, 3], y=T[1, 3], z=T[2, 3]
                    ),
                    rotation=w.message(
                        "geometry_msgs/msg/Quaternion", x=q[1], y=q[2], z=q[3], w=q[0]
                    ),
                ),
            )
        )
    w.write(
        topic,
        "tf2_msgs/msg/TFMessage",
        w.message("tf2_msgs/msg/TFMessage", transforms=transforms),
        t_ns,
    )


def _odometry(w: BagWriter, t_ns: int, x: float) -> None:
    pose = w.message(
        "geometry_msgs/msg/Pose",
        position=w.message("geometry_msgs/msg/Point", x=x, y=0.0, z=0.0),
        orientation=w.message("geometry_msgs/msg/Quaternion", x=0.0, y=0.0, z=0.0, w=1.0),
    )
    twist = w.message(
        "geometry_msgs/msg/Twist",
        linear=w.message("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0),
        angular=w.message("geometry_msgs/msg/Vector3", x=0.0, y=0.0, z=0.0),
    )
    msg = w.message(
        "nav_msgs/msg/Odometry",
        header=w.header(t_ns, "odom"),
        child_frame_id="base_link",
        pose=w.message("geometry_msgs/msg/PoseWithCovariance", pose=pose, covariance=np.zeros(36)),
        twist=w.message(
            "geometry_msgs/msg/TwistWithCovariance", twist=twist, covariance=np.zeros(36)
        ),
    )
    w.write("/odom", "nav_msgs/msg/Odometry", msg, t_ns)


def _navsat(w: BagWriter, t_ns: int, lat: float, lon: float, alt: float, status: int) -> None:
    msg = w.message(
        "sensor_msgs/msg/NavSatFix",
        header=w.header(t_ns, "gps"),
        status=w.message("sensor_msgs/msg/NavSatStatus", status=status, service=1),
        latitude=lat,
        longitude=lon,
        altitude=alt,
        position_covariance=np.diag([0.04, 0.04, 0.16]).ravel(),
        position_covariance_type=2,
    )
    w.write("/fix", "sensor_msgs/msg/NavSatFix", msg, t_ns)


@pytest.mark.parametrize("storage", STORAGES)
def test_bag_without_sensor_topics_is_one_line_and_exit_2(tmp_path: Path, storage: str) -> None:
    path = _bag_path(tmp_path, storage, "odom_only")
    with BagWriter(path, storage) as w:
        for k in range(3):
            _odometry(w, 10**9 + k * 10**8, 0.1 * k)
            _tf(w, "/tf", 10**9 + k * 10**8, [("odom", "base_link", make_T(np.eye(3), [k, 0, 0]))])
    proc = _inspect(path)
    assert proc.returncode == 2, proc.stdout + proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "Traceback" not in proc.stderr
    assert "no sensor topic" in lines[0] and "/odom (nav_msgs/msg/Odometry)" in lines[0]
    with pytest.raises(DatasetError, match="no sensor topic"):
        open_dataset(path)


def _rig_bag(path: Path, storage: str, configs: dict, **extra) -> dict[str, np.ndarray]:
    """IMU (imu_link), laser (laser), camera + CameraInfo (cam); /tf_static and /tf."""
    t0 = configs["t0"]
    T_base_imu = make_T(Rotation.from_euler("z", 90, degrees=True).as_matrix(), [0.1, 0, 0.2])
    T_base_laser = make_T(
        Rotation.from_euler("xyz", [3, -2, 45], degrees=True).as_matrix(), [0.3, -0.1, 0.5]
    )
    T_base_cam = make_T(
        Rotation.from_euler("xyz", [-90, 0, -90], degrees=True).as_matrix(), [0.35, 0.0, 0.45]
    )
    with BagWriter(path, storage) as w:
        _tf(
            w,
            "/tf_static",
            t0,
            [("base_link", "imu_link", T_base_imu), ("base_link", "laser", T_base_laser)],
        )
        for k in range(4):
            t = t0 + k * 10**8
            moving = make_T(np.eye(3), [k * 0.5, 0.0, 0.0])
            _tf(w, "/tf", t, [("odom", "base_link", moving), ("base_link", "cam", T_base_cam)])
            w.imu("/imu", t, np.zeros(3), np.array([0, 0, 9.8]), "imu_link")
            w.scan("/scan", LaserScan(t + 1, np.ones(10, np.float32), -1.0, 0.2), 0.1, 5.0, "laser")
            cam = configs["camera"]
            w.image(
                "/cam0/image_raw", t + 2, np.zeros(cam.resolution[::-1], np.uint8), "mono8", "cam"
            )
            w.camera_info("/cam0/camera_info", t + 2, cam, "cam")
            if extra.get("odometry"):
                _odometry(w, t + 3, 0.5 * k)
            if extra.get("navsat"):
                for lat, lon, alt, status, dt in extra["navsat"][k]:
                    _navsat(w, t + dt, lat, lon, alt, status)
    return {"imu": T_base_imu, "laser": T_base_laser, "cam": T_base_cam}


@pytest.mark.parametrize("storage", STORAGES)
def test_tf_static_and_static_tf_give_the_extrinsics(tmp_path: Path, storage: str, configs) -> None:
    path = _bag_path(tmp_path, storage, "rig")
    T = _rig_bag(path, storage, configs)
    ds = open_dataset(path)
    B = invert_T(T["imu"])  # the body is the IMU's frame
    np.testing.assert_allclose(ds.imus["imu0"].T_BS, np.eye(4), atol=1e-12)
    np.testing.assert_allclose(ds.lasers["scan0"].T_BS, B @ T["laser"], atol=1e-9)
    np.testing.assert_allclose(
        ds.cameras["cam0"].T_BS, B @ T["cam"], atol=1e-9
    )  # static part of /tf
    assert not any("no extrinsics" in w for w in ds.warnings)
    plain = open_dataset(path, BagOptions(tf_static=False))  # negative control
    assert plain.lasers["scan0"].T_BS is None and any("no extrinsics" in w for w in plain.warnings)


def test_navsatfix_becomes_dataset_gnss_in_enu(tmp_path: Path, configs) -> None:
    """Small steps north and east from a reference must come out as the meridian and
    prime-vertical radii say (an independent first-order check of the geodetic chain)."""
    lat0, lon0, alt0 = 48.1372, 11.5756, 519.0
    dlat, dlon = 2e-6, 3e-6
    fixes = [[(lat0 + k * dlat, lon0 + k * dlon, alt0 + 0.5 * k, 0, 5)] for k in range(4)]
    fixes[2].append((0.0, 0.0, 0.0, -1, 7))  # STATUS_NO_FIX: left out
    path = _bag_path(tmp_path, "mcap", "gps")
    _rig_bag(path, "mcap", configs, navsat=fixes)
    ds = open_dataset(path)
    assert ds.gnss is not None and len(ds.gnss) == 4
    e2 = WGS84_F * (2 - WGS84_F)
    s = np.sin(np.radians(lat0))
    M = WGS84_A * (1 - e2) / (1 - e2 * s**2) ** 1.5
    N = WGS84_A / np.sqrt(1 - e2 * s**2)
    k = np.arange(4)
    np.testing.assert_allclose(
        ds.gnss.p_W[:, 0], k * np.radians(dlon) * N * np.cos(np.radians(lat0)), atol=1e-4
    )
    np.testing.assert_allclose(ds.gnss.p_W[:, 1], k * np.radians(dlat) * M, atol=1e-4)
    np.testing.assert_allclose(ds.gnss.p_W[:, 2], 0.5 * k, atol=1e-4)
    assert ds.gnss.sigma_m == pytest.approx(0.2)
    assert any("1 without a fix left out" in w for w in ds.warnings)
    far = geodetic_to_enu(
        np.array([lat0 + 0.1]), np.array([lon0]), np.array([alt0]), (lat0, lon0, alt0)
    )
    assert (
        11_100 < far[0, 1] < 11_140 and far[0, 2] < -9.0
    )  # 0.1° north: ~11.1 km, below the tangent plane


def test_explicit_camchain_beats_camera_info_and_inspect_says_so(tmp_path: Path, configs) -> None:
    path = _bag_path(tmp_path, "mcap", "cc")
    _rig_bag(path, "mcap", configs)
    cam = configs["camera"]
    w, h = cam.resolution
    camchain = tmp_path / "camchain.yaml"
    camchain.write_text(
        f"cam0:\n  camera_model: pinhole\n  intrinsics: [111.0, 112.0, 13.0, 14.0]\n"
        f"  distortion_model: none\n  distortion_coeffs: []\n  resolution: [{w}, {h}]\n"
        "  rostopic: /cam0/image_raw\n"
    )
    assert open_dataset(path).cameras["cam0"].intrinsics == tuple(cam.intrinsics)
    ds = open_dataset(path, BagOptions(camchain=camchain))
    assert ds.cameras["cam0"].intrinsics == (111.0, 112.0, 13.0, 14.0)
    assert ds.intrinsics_sources["cam0"].startswith(f"camchain {camchain}")
    assert "CameraInfo /cam0/camera_info not used" in ds.intrinsics_sources["cam0"]
    topics = tmp_path / "topics.yaml"
    topics.write_text(f"camchain: {camchain}\n")
    proc = _inspect(path, "--topics", str(topics))
    assert "camchain" in proc.stdout and "not used" in proc.stdout, proc.stdout + proc.stderr


def test_odometry_topic_as_ground_truth_of_the_body(tmp_path: Path, configs) -> None:
    """Odometry of base_link, moved to the body (the IMU frame) by /tf_static."""
    path2 = _bag_path(tmp_path, "mcap", "truth2")
    T = _rig_bag(path2, "mcap", configs, odometry=True)
    ds = open_dataset(path2, BagOptions(ground_truth="/odom"))
    states = ds.ground_truth.states
    assert len(states) == 4
    poses = states.poses()
    for k in range(4):
        T_odom_base = make_T(np.eye(3), [0.5 * k, 0.0, 0.0])
        np.testing.assert_allclose(poses[k], T_odom_base @ T["imu"], atol=1e-9)
    np.testing.assert_allclose(states.v_W_B[:, 0], 5.0, atol=1e-9)  # 0.5 m every 0.1 s
    assert open_dataset(path2).ground_truth is None  # never chosen automatically
    with pytest.raises(
        DatasetError, match="ground_truth topic '/scan' is sensor_msgs/msg/LaserScan"
    ):
        open_dataset(path2, BagOptions(ground_truth="/scan"))

"""The topic mapping: options file, and the rule that chooses what is not given."""

from __future__ import annotations

from pathlib import Path

import pytest
from hybridnav.datasets.errors import ConfigError, DatasetError
from hybridnav.datasets.topics import BagOptions, TopicInfo, load_bag_options, select_topics

BAG = Path("x.bag")
IMU, SCAN, MULTI = (
    "sensor_msgs/msg/Imu",
    "sensor_msgs/msg/LaserScan",
    "sensor_msgs/msg/MultiEchoLaserScan",
)
IMAGE, COMPRESSED = "sensor_msgs/msg/Image", "sensor_msgs/msg/CompressedImage"
INFO = "sensor_msgs/msg/CameraInfo"


def test_rule_on_a_typical_bag() -> None:
    topics = [
        TopicInfo("/imu/data", IMU, 2000),
        TopicInfo("/imu/raw", IMU, 4000),
        TopicInfo("/vertical", MULTI, 40),
        TopicInfo("/horizontal", SCAN, 40),
        TopicInfo("/left/image_raw", IMAGE, 10),
        TopicInfo("/left/image_raw/compressed", COMPRESSED, 10),
        TopicInfo("/left/camera_info", INFO, 10),
        TopicInfo("/right/image_raw/compressed", COMPRESSED, 10),
        TopicInfo("/right/camera_info", INFO, 10),
        TopicInfo("/tf", "tf2_msgs/msg/TFMessage", 100),
    ]
    sel = select_topics(BAG, topics, BagOptions())
    assert sel.imu == "/imu/raw"
    assert sel.warnings == ["several IMU topics: using /imu/raw, not /imu/data"]
    assert sel.lasers == {"scan0": "/horizontal", "scan1": "/vertical"}
    assert sel.cameras == {"cam0": "/left/image_raw", "cam1": "/right/image_raw/compressed"}
    assert sel.camera_info == {"cam0": "/left/camera_info", "cam1": "/right/camera_info"}


def test_given_topics_win_and_others_are_chosen() -> None:
    topics = [TopicInfo("/a", SCAN, 5), TopicInfo("/b", SCAN, 5), TopicInfo("/imu", IMU, 9)]
    sel = select_topics(BAG, topics, BagOptions(lasers={"scan0": "/b"}))
    assert sel.lasers == {"scan0": "/b"} and sel.imu == "/imu"
    sel = select_topics(BAG, topics, BagOptions(lasers={"scan0": "/b"}, auto_select=False))
    assert sel.imu is None


def test_single_camera_pairs_with_single_info() -> None:
    topics = [TopicInfo("/camera/image", IMAGE, 5), TopicInfo("/info", INFO, 5)]
    assert select_topics(BAG, topics, BagOptions()).camera_info == {"cam0": "/info"}


def test_missing_and_mistyped_topics() -> None:
    topics = [TopicInfo("/imu", IMU, 9)]
    with pytest.raises(DatasetError, match=r"no topic '/scan' \(requested for scan0\)"):
        select_topics(BAG, topics, BagOptions(lasers={"scan0": "/scan"}))
    with pytest.raises(
        DatasetError, match="is sensor_msgs/msg/Imu, expected sensor_msgs/msg/Image"
    ):
        select_topics(BAG, topics, BagOptions(cameras={"cam0": "/imu"}))
    with pytest.raises(DatasetError, match="camera_info given for cam1"):
        select_topics(
            BAG,
            [*topics, TopicInfo("/i", INFO, 1)],
            BagOptions(camera_info={"cam1": "/i"}),
        )


def test_options_file_relative_paths(tmp_path: Path) -> None:
    path = tmp_path / "sub" / "topics.yaml"
    path.parent.mkdir()
    path.write_text(
        "imu: /imu\nlasers: {scan0: /h, scan1: /v}\nextrinsics: urdf/rig.urdf\nname: walk\n"
        "stand: {type: hoang2014}\nkind: calibration\n"
    )
    opts = load_bag_options(path)
    assert opts.extrinsics == (tmp_path / "sub" / "urdf" / "rig.urdf").resolve()
    assert opts.lasers == {"scan0": "/h", "scan1": "/v"} and opts.stand.type == "hoang2014"


@pytest.mark.parametrize(
    ("text", "record", "problem"),
    [
        ("imu_topic: /imu\n", "key 'imu_topic'", "Extra inputs are not permitted"),
        ("lasers: {laser: /h}\n", "key 'lasers'", "must look like scan<N>"),
        ("auto_select: maybe\n", "key 'auto_select'", "valid boolean"),
        ("stand: {type: cube}\n", "key 'stand'", "'cube'"),
        ("- a\n", None, "expected a mapping"),
        ("kind: calibration\n", "key '(top level)'", "needs a stand"),
    ],
)
def test_options_file_errors(tmp_path: Path, text: str, record, problem: str) -> None:
    path = tmp_path / "topics.yaml"
    path.write_text(text)
    with pytest.raises(ConfigError) as info:
        load_bag_options(path)
    assert info.value.path == path and info.value.record == record
    assert problem in info.value.problem


def test_empty_options_file(tmp_path: Path) -> None:
    path = tmp_path / "topics.yaml"
    path.write_text("")
    assert load_bag_options(path) == BagOptions()

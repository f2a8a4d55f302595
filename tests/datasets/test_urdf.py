"""URDF of fixed joints -> T_BS; malformed URDFs give ConfigError naming the joint."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from hybridnav.datasets.errors import ConfigError
from hybridnav.datasets.urdf import load_urdf
from scipy.spatial.transform import Rotation


def _urdf(tmp_path: Path, body: str) -> Path:
    path = tmp_path / "r.urdf"
    path.write_text(f'<robot name="r">{body}</robot>')
    return path


def test_chain_and_rpy_convention(tmp_path: Path) -> None:
    path = _urdf(
        tmp_path,
        '<link name="a"/><link name="b"/><link name="c"/>'
        '<joint name="ab" type="fixed"><parent link="a"/><child link="b"/>'
        '<origin xyz="1 2 3" rpy="0.1 0.2 0.3"/></joint>'
        '<joint name="bc" type="fixed"><parent link="b"/><child link="c"/>'
        '<origin xyz="0 0 1"/></joint>',
    )
    tree = load_urdf(path)
    assert tree.root == "a"
    R = Rotation.from_euler("ZYX", [0.3, 0.2, 0.1]).as_matrix()  # yaw, pitch, roll
    T_a_c = tree.T("a", "c")
    np.testing.assert_allclose(T_a_c[:3, :3], R, atol=1e-12)
    np.testing.assert_allclose(T_a_c[:3, 3], np.array([1, 2, 3]) + R @ [0, 0, 1], atol=1e-12)
    np.testing.assert_allclose(tree.T("c", "a") @ T_a_c, np.eye(4), atol=1e-12)


def test_backpack_urdf(real_dir: Path) -> None:
    tree = load_urdf(real_dir / "cartographer-backpack-2d" / "backpack_2d.urdf")
    assert tree.root == "base_link"
    np.testing.assert_allclose(
        tree.T("imu_link", "horizontal_laser_link")[:3, 3], [0.1007, 0, 0.0558]
    )
    T = tree.T("imu_link", "vertical_laser_link")
    np.testing.assert_allclose(T[:3, 3], [0.1007, 0, 0.1814])
    np.testing.assert_allclose(T[:3, 0], [0, 0, 1], atol=1e-5)  # the vertical laser's x looks up


@pytest.mark.parametrize(
    ("body", "record", "problem"),
    [
        ('<link name="a"/><link name="b"/><joint name="j" type="revolute"><parent link="a"/>'
         '<child link="b"/></joint>', "joint 'j'", "only fixed joints"),
        ('<link name="a"/><joint name="j" type="fixed"><parent link="a"/><child link="z"/>'
         "</joint>", "joint 'j'", "unknown link 'z'"),
        ('<link name="a"/><link name="b"/><joint name="j" type="fixed"><parent link="a"/>'
         '<child link="b"/><origin xyz="1 2"/></joint>', "joint 'j'", "is not 3 finite numbers"),
        ('<link name="a"/><link name="b"/><joint name="j" type="fixed"><parent link="a"/>'
         '<child link="b"/><origin rpy="x 0 0"/></joint>', "joint 'j'", "is not 3 numbers"),
        ('<link name="a"/><link name="b"/>', None, "single tree"),
    ],
)  # fmt: skip
def test_bad_urdf(tmp_path: Path, body: str, record, problem: str) -> None:
    path = _urdf(tmp_path, body)
    with pytest.raises(ConfigError) as info:
        tree = load_urdf(path)
        tree.T("a", "b")
    assert info.value.path == path and info.value.record == record
    assert problem in info.value.problem


def test_not_xml_or_not_robot(tmp_path: Path) -> None:
    path = tmp_path / "x.urdf"
    path.write_text("<robot><link name='a'>")
    with pytest.raises(ConfigError, match="not valid XML"):
        load_urdf(path)
    path.write_text("<sdf/>")
    with pytest.raises(ConfigError, match="expected <robot>"):
        load_urdf(path)

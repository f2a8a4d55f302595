"""Sensor placements from a URDF of fixed joints.

ROS users already describe where their sensors sit in a URDF; reading it
spares them a second, hand-copied extrinsics file that can drift out of
date.  Only the kinematic tree is used: ``<link name>`` and ``<joint>`` with
``<parent link>``, ``<child link>`` and ``<origin xyz rpy>``.  A joint's
transform is ``T_parent_child = Trans(xyz) · Rz(yaw) · Ry(pitch) · Rx(roll)``
(URDF's fixed-axis roll-pitch-yaw).  A chain through a joint that is not
``fixed`` is refused, because a moving joint has no constant ``T_BS``.
"""

from __future__ import annotations

import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from hybridnav.datasets.errors import ConfigError
from hybridnav.datasets.geometry import invert_T, make_T
from scipy.spatial.transform import Rotation


@dataclass(frozen=True)
class Joint:
    """One joint: its name, type and the transform from child to parent."""

    name: str
    type: str
    parent: str
    child: str
    T_parent_child: np.ndarray


@dataclass(frozen=True)
class UrdfTree:
    """The links and joints of a URDF, enough to chain transforms between any two links."""

    path: Path
    links: frozenset[str]
    joints: dict[str, Joint]
    """Child link -> the joint that attaches it to its parent."""

    @property
    def root(self) -> str:
        """The one link that is no joint's child."""
        roots = sorted(self.links - set(self.joints))
        return roots[0]

    def T_root(self, link: str) -> np.ndarray:
        """``T_root_link``: the pose of ``link`` in the tree's root link.

        Raises:
            ConfigError: an unknown link, or a chain through a non-fixed joint.
        """
        if link not in self.links:
            raise ConfigError(self.path, f"no link named {link!r} in the URDF")
        T = np.eye(4)
        visited = {link}
        while link in self.joints:
            joint = self.joints[link]
            if joint.parent in visited:
                raise ConfigError(self.path, "the joints form a loop", f"joint '{joint.name}'")
            visited.add(joint.parent)
            if joint.type != "fixed":
                raise ConfigError(
                    self.path,
                    f"joint is {joint.type}, only fixed joints give a constant sensor pose",
                    f"joint '{joint.name}'",
                )
            T = joint.T_parent_child @ T
            link = joint.parent
        return T

    def T(self, a: str, b: str) -> np.ndarray:
        """``T_a_b``: maps points in link ``b`` into link ``a``."""
        return invert_T(self.T_root(a)) @ self.T_root(b)


def _floats(text: str | None, n: int, path: Path, where: str, attr: str) -> np.ndarray:
    if text is None:
        return np.zeros(n)
    try:
        values = np.array([float(v) for v in text.split()])
    except ValueError as exc:
        raise ConfigError(path, f"{attr}={text!r} is not {n} numbers", where) from exc
    if values.shape != (n,) or not np.all(np.isfinite(values)):
        raise ConfigError(path, f"{attr}={text!r} is not {n} finite numbers", where)
    return values


def _joint(element: ET.Element, path: Path) -> Joint:
    name = element.get("name", "")
    where = f"joint '{name}'"
    parent, child = element.find("parent"), element.find("child")
    if parent is None or child is None or not parent.get("link") or not child.get("link"):
        raise ConfigError(path, "joint needs <parent link=...> and <child link=...>", where)
    origin = element.find("origin")
    xyz = _floats(None if origin is None else origin.get("xyz"), 3, path, where, "xyz")
    rpy = _floats(None if origin is None else origin.get("rpy"), 3, path, where, "rpy")
    R = Rotation.from_euler("xyz", rpy).as_matrix()
    return Joint(
        name=name,
        type=element.get("type", ""),
        parent=str(parent.get("link")),
        child=str(child.get("link")),
        T_parent_child=make_T(R, xyz),
    )


def load_urdf(path: Path | str) -> UrdfTree:
    """Parse a URDF file into its kinematic tree.

    Raises:
        ConfigError: not XML, not a ``<robot>``, a joint naming an unknown link, a link
            with two parents, or a tree without a single root.
    """
    path = Path(path)
    if not path.is_file():
        raise ConfigError(path, "file not found")
    try:
        robot = ET.parse(path).getroot()
    except ET.ParseError as exc:
        raise ConfigError(path, f"not valid XML ({exc})", f"line {exc.position[0]}") from exc
    if robot.tag != "robot":
        raise ConfigError(path, f"root element is <{robot.tag}>, expected <robot> (a URDF)")
    links = frozenset(link.get("name", "") for link in robot.findall("link"))
    joints: dict[str, Joint] = {}
    for element in robot.findall("joint"):
        joint = _joint(element, path)
        for link in (joint.parent, joint.child):
            if link not in links:
                raise ConfigError(path, f"unknown link {link!r}", f"joint '{joint.name}'")
        if joint.child in joints:
            raise ConfigError(
                path, f"link {joint.child!r} has two parents", f"joint '{joint.name}'"
            )
        joints[joint.child] = joint
    if len(links - set(joints)) != 1:
        raise ConfigError(path, "the links do not form a single tree (need exactly one root)")
    return UrdfTree(path, links, joints)

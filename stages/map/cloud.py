"""The map cloud on disk (``map.ply``) and its comparison with the scene's truth."""

from __future__ import annotations

import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import open3d as o3d
from hybridnav.datasets.errors import DatasetError


@dataclass(frozen=True)
class MapCloud:
    """The finished map: points, colours and which points a camera coloured."""

    points_W: np.ndarray
    """(N, 3) float64, world frame."""
    rgb: np.ndarray
    """(N, 3) uint8."""
    colored: np.ndarray
    """(N,) bool."""


def write_ply(path: Path, cloud: MapCloud) -> None:
    """``map.ply``: binary PLY, ``x y z`` (double), ``red green blue`` and ``colored`` (uchar).

    Every point has an RGB (PLY gives all vertices the same properties); ``colored`` says
    whether it came from a camera image (1) or is the neutral stand-in colour (0).  An
    empty cloud (a dataset without a laser) gets the same header and no vertex, written
    here because open3d refuses to write one.
    """
    if len(cloud.points_W) == 0:
        path.write_bytes(ply_header(0))
        return
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.ascontiguousarray(cloud.points_W, float)))
    pc.point.colors = o3d.core.Tensor(np.ascontiguousarray(cloud.rgb, np.uint8))
    pc.point.colored = o3d.core.Tensor(cloud.colored.astype(np.uint8).reshape(-1, 1))
    if not o3d.t.io.write_point_cloud(str(path), pc, write_ascii=False):
        raise OSError(f"{path}: open3d could not write the cloud")


PLY_VERTEX = np.dtype(
    [("x", "<f8"), ("y", "<f8"), ("z", "<f8")]
    + [(name, "u1") for name in ("red", "green", "blue", "colored")]
)
"""One vertex of ``map.ply`` as ``write_ply`` lays it out (binary little endian)."""


def ply_header(vertices: int) -> bytes:
    """The header of a ``map.ply`` of ``vertices`` points (the layout of ``PLY_VERTEX``)."""
    lines = ["ply", "format binary_little_endian 1.0", f"element vertex {vertices}"]
    lines += [f"property {'double' if k == 'f8' else 'uchar'} {name}" for name, k in
              ((n, PLY_VERTEX[n].str[1:]) for n in PLY_VERTEX.names)]  # fmt: skip
    return ("\n".join([*lines, "end_header"]) + "\n").encode("ascii")


def ply_records(cloud: MapCloud) -> bytes:
    """The vertex bytes of ``cloud`` (``PLY_VERTEX`` rows)."""
    rows = np.empty(len(cloud.points_W), PLY_VERTEX)
    for k, axis in enumerate("xyz"):
        rows[axis] = cloud.points_W[:, k]
    for k, name in enumerate(("red", "green", "blue")):
        rows[name] = cloud.rgb[:, k]
    rows["colored"] = cloud.colored
    return rows.tobytes()


class PlyStream:
    """A PLY written part by part: vertices go to ``<path>.body`` as they come, and
    ``close`` writes the header (which must hold the count) and copies the body after
    it, so the cloud never has to be in memory whole."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self.body = path.with_name(path.name + ".body")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self._fh = open(self.body, "wb")  # noqa: SIM115 (closed in close)
        self.vertices = 0

    def write(self, cloud: MapCloud) -> None:
        self._fh.write(ply_records(cloud))
        self.vertices += len(cloud.points_W)

    def close(self) -> None:
        self._fh.close()
        with open(self.path, "wb") as out, open(self.body, "rb") as body:
            out.write(ply_header(self.vertices))
            shutil.copyfileobj(body, out, 1 << 22)
        self.body.unlink()


def read_ply(path: Path) -> MapCloud:
    """Read a ``map.ply`` written by ``write_ply`` (or any PLY; no colours = uncoloured)."""
    if not path.is_file():
        raise DatasetError(path, "point cloud not found")
    pc = o3d.t.io.read_point_cloud(str(path))
    n = pc.point.positions.shape[0]
    pts = pc.point.positions.numpy().astype(float)
    rgb = pc.point.colors.numpy() if "colors" in pc.point else np.zeros((n, 3))
    if rgb.dtype != np.uint8:
        rgb = np.clip(np.rint(rgb * 255.0), 0, 255)
    colored = (
        pc.point.colored.numpy().ravel().astype(bool)
        if "colored" in pc.point
        else np.full(n, "colors" in pc.point)
    )
    return MapCloud(pts, rgb.astype(np.uint8), colored)


def mesh_distance(mesh_path: Path) -> Callable[[np.ndarray], np.ndarray]:
    """Unsigned distance of points to the surfaces of ``mesh_path`` (``world.ply``).

    Uses open3d's ``RaycastingScene.compute_distance`` (exact closest-point distance).  The
    mesh is read and indexed once, however many point sets are measured against it.
    """
    mesh = o3d.t.io.read_triangle_mesh(str(mesh_path))
    if mesh.triangle.indices.shape[0] == 0:
        raise DatasetError(mesh_path, "no triangles in the mesh")
    scene = o3d.t.geometry.RaycastingScene()
    scene.add_triangles(
        mesh.vertex.positions.to(o3d.core.float32), mesh.triangle.indices.to(o3d.core.uint32)
    )

    def distances(points: np.ndarray) -> np.ndarray:
        query = o3d.core.Tensor(np.ascontiguousarray(points, np.float32))
        return scene.compute_distance(query).numpy().astype(float)

    return distances

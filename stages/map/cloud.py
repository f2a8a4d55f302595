"""The map cloud on disk (``map.ply``) and its comparison with the scene's truth."""

from __future__ import annotations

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


def remove_outliers(points: np.ndarray, neighbors: int, std_ratio: float) -> np.ndarray:
    """Mask of the points open3d's statistical outlier filter keeps.

    The legacy ``PointCloud.remove_statistical_outlier`` is used: the same filter as the
    tensor API's, 1.5x faster on a 10^6-point map here.
    """
    if len(points) <= neighbors:
        return np.ones(len(points), bool)
    cloud = o3d.geometry.PointCloud(o3d.utility.Vector3dVector(np.asarray(points, np.float64)))
    _, kept = cloud.remove_statistical_outlier(neighbors, std_ratio)
    keep = np.zeros(len(points), bool)
    keep[np.asarray(kept, dtype=np.int64)] = True
    return keep


_PLY_PROPERTIES = (
    ("double", "x"), ("double", "y"), ("double", "z"),
    ("uchar", "red"), ("uchar", "green"), ("uchar", "blue"), ("uchar", "colored"),
)  # fmt: skip


def write_ply(path: Path, cloud: MapCloud) -> None:
    """``map.ply``: binary PLY, ``x y z`` (double), ``red green blue`` and ``colored`` (uchar).

    Every point has an RGB (PLY gives all vertices the same properties); ``colored`` says
    whether it came from a camera image (1) or is the neutral stand-in colour (0).  An
    empty cloud (a dataset without a laser) gets the same header and no vertex, written
    here because open3d refuses to write one.
    """
    if len(cloud.points_W) == 0:
        props = "".join(f"property {t} {n}\n" for t, n in _PLY_PROPERTIES)
        header = f"ply\nformat binary_little_endian 1.0\nelement vertex 0\n{props}end_header\n"
        path.write_bytes(header.encode("ascii"))
        return
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(np.ascontiguousarray(cloud.points_W, float)))
    pc.point.colors = o3d.core.Tensor(np.ascontiguousarray(cloud.rgb, np.uint8))
    pc.point.colored = o3d.core.Tensor(cloud.colored.astype(np.uint8).reshape(-1, 1))
    if not o3d.t.io.write_point_cloud(str(path), pc, write_ascii=False):
        raise OSError(f"{path}: open3d could not write the cloud")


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

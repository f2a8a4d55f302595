"""The calibration scene: the stand and the background in one open3d ``RaycastingScene``.

Surfaces are triangle meshes with a material; each carries its own 2-D
pattern frame so that shading is computed on the surface (exact circles for
the ring markers, exact squares for a chessboard) rather than from the mesh.
The stand is built in its frame O straight from the stand definition of
``datasets/stands.py`` (SPEC section 3) and placed in the world by ``T_W_O``.

World frame of a calibration session: the camera frame (W = C), see
``calibration.py``.
"""

from __future__ import annotations

import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass, replace

import numpy as np
import open3d as o3d
from hybridnav.datasets.geometry import transform_points
from hybridnav.datasets.simulate.materials import (
    PLATE_GREY,
    PLATE_ORANGE,
    WHITE,
    Checker,
    Mark,
    Material,
    shade,
)
from hybridnav.datasets.simulate.raycast import Hits, cast
from hybridnav.datasets.stands import CheckerboardStand, Morozov2024Stand, RingStand

LIGHT_DIR = np.array([0.25, -0.85, -0.46]) / np.linalg.norm([0.25, -0.85, -0.46])
"""Direction towards the (directional) light in W: above, slightly left and behind the camera."""
AMBIENT, DIFFUSE = 0.45, 0.55
LASER_FULL_ENERGY_RANGE_M = 10.0
"""Within this range a surface returns its full energy; beyond it falls off as 1/r²."""
TAB_SEGMENTS = 128

_Y, _Z = np.array([0.0, 1.0, 0.0]), np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class LaserTerms:
    """What a laser ray's return depends on, per ray (0 where the ray hits nothing)."""

    gain: np.ndarray
    """Returned energy: reflectance · |cos incidence| · range fall-off."""
    reflectance: np.ndarray
    cos_incidence: np.ndarray


@dataclass(frozen=True)
class Surface:
    """A triangle mesh with a material and the frame its pattern is drawn in.

    Attributes:
        name: what it is (``front_plate``, ``tab_A``, ``box_3`` ...), for debugging.
        vertices: (V, 3) in the frame the surface is given in.
        triangles: (T, 3) vertex indices.
        material: colour, pattern and laser reflectance.
        origin: origin of the pattern coordinates (u, v).
        axes: (2, 3) pattern axes u, v in the plane of a planar surface; ``None``
            gives every triangle its own axes from its normal (textured solids).
    """

    name: str
    vertices: np.ndarray
    triangles: np.ndarray
    material: Material
    origin: np.ndarray
    axes: np.ndarray | None = None

    def transformed(self, T: np.ndarray) -> Surface:
        """The same surface moved by ``T`` (e.g. from O to W with ``T_W_O``)."""
        axes = None if self.axes is None else self.axes @ T[:3, :3].T
        return replace(
            self,
            vertices=transform_points(T, self.vertices),
            origin=transform_points(T, self.origin),
            axes=axes,
        )


def _planar(
    name: str,
    yz: np.ndarray,
    x: float,
    material: Material,
    origin_yz: tuple[float, float] = (0.0, 0.0),
) -> Surface:
    """A convex polygon (fan-triangulated) in the plane x = const of O."""
    vertices = np.column_stack([np.full(len(yz), x), yz[:, 0], yz[:, 1]])
    triangles = np.array([[0, i, i + 1] for i in range(1, len(yz) - 1)])
    origin = np.array([x, origin_yz[0], origin_yz[1]])
    return Surface(name, vertices, triangles, material, origin, np.stack([_Y, _Z]))


def _tab(name: str, centre_yz: np.ndarray, stand: RingStand) -> Surface:
    phi = np.arange(TAB_SEGMENTS) * (2.0 * math.pi / TAB_SEGMENTS)
    # Circumscribed polygon, so the disc of radius r_tab is wholly inside the mesh.
    r = stand.r_tab / math.cos(math.pi / TAB_SEGMENTS)
    rim = centre_yz + r * np.column_stack([np.cos(phi), np.sin(phi)])
    material = Material(WHITE, 0.85, marks=(Mark(0.0, 0.0, stand.r_in, stand.r_out),))
    return _planar(name, rim, 0.0, material, (float(centre_yz[0]), float(centre_yz[1])))


def stand_surfaces_O(stand: Morozov2024Stand | RingStand | CheckerboardStand) -> list[Surface]:
    """The stand's surfaces in its frame O (SPEC 3.1-3.3)."""
    if isinstance(stand, CheckerboardStand):
        cols, rows = stand.inner_corners
        sq = stand.square
        checker = Checker(-(cols + 1) * sq / 2.0, -(rows + 1) * sq / 2.0, sq, cols + 1, rows + 1)
        board = Material(WHITE, 0.85, checker=checker)
        return [_planar("board", stand.outline_yz(), 0.0, board)]
    surfaces = [_planar("front_plate", stand.front_plate_yz(), 0.0, Material(PLATE_GREY, 0.6))]
    if isinstance(stand, Morozov2024Stand):
        back = Material(PLATE_ORANGE, 0.7)
        surfaces.append(_planar("back_plate", stand.back_plate_yz(), stand.d, back))
    for name, centre in zip("ABCD", stand.ring_centres_O(), strict=True):
        surfaces.append(_tab(f"tab_{name}", centre[1:], stand))
    return surfaces


class SceneModel:
    """Surfaces in W cast and shaded together; geometry id k is ``surfaces[k]``."""

    def __init__(self, surfaces: Sequence[Surface], tiles: np.ndarray) -> None:
        self.surfaces = list(surfaces)
        self.tiles = tiles
        self.scene = o3d.t.geometry.RaycastingScene()
        self._normals: list[np.ndarray] = []
        self._axes: list[np.ndarray] = []
        self._light: list[np.ndarray] = []
        for k, s in enumerate(self.surfaces):
            gid = self.scene.add_triangles(
                o3d.core.Tensor(np.asarray(s.vertices, dtype=np.float32)),
                o3d.core.Tensor(np.asarray(s.triangles, dtype=np.uint32)),
            )
            if gid != k or k >= 65535:
                raise RuntimeError(f"open3d gave geometry id {gid} to surface {k}")
            n = _triangle_normals(s.vertices, s.triangles)
            self._normals.append(n)
            self._axes.append(_triangle_axes(n) if s.axes is None else s.axes[None, :, :])
            light = AMBIENT + DIFFUSE * np.abs(n @ LIGHT_DIR)
            self._light.append(light[:1] if np.ptp(light) < 1e-12 else light)

    def cast(self, origins: np.ndarray, dirs: np.ndarray) -> Hits:
        """Cast rays ``origins + t·dirs`` (unit dirs, W)."""
        return cast(self.scene, origins, dirs)

    def _groups(
        self, hits: Hits, origins: np.ndarray, dirs: np.ndarray
    ) -> Iterator[tuple[int, np.ndarray, np.ndarray, np.ndarray]]:
        """Hits grouped by surface: (surface index, ray indices, primitive ids, points W)."""
        idx = np.flatnonzero(hits.hit)
        gids = hits.geometry_ids[idx].astype(np.uint16)  # a stable sort of uint16 is a radix sort
        order = np.argsort(gids, kind="stable")
        idx, gids = idx[order], gids[order]
        o = origins if origins.shape[0] == 1 else origins[idx]
        points = o + dirs[idx] * hits.t_hit[idx, None]
        prims = hits.primitive_ids[idx]
        starts = np.flatnonzero(np.diff(gids.astype(np.int64), prepend=-1))
        ends = np.append(starts[1:], idx.shape[0])
        for a, b in zip(starts, ends, strict=True):
            yield int(gids[a]), idx[a:b], prims[a:b], points[a:b]

    def shade(
        self, hits: Hits, origins: np.ndarray, dirs: np.ndarray, background: float = 0.3
    ) -> tuple[np.ndarray, np.ndarray]:
        """Lit BGR values (N, 3) and labels (N,) (``gid·1000 + region``, -1 on a miss)."""
        n = hits.t_hit.shape[0]
        values = np.full((n, 3), background)
        labels = np.full(n, -1, dtype=np.int64)
        for k, idx, prim, p in self._groups(hits, origins, dirs):
            sh = shade(self.surfaces[k].material, self._uv(k, prim, p), self.tiles)
            light = self._light[k]
            values[idx] = sh.albedo * (light[prim] if light.shape[0] > 1 else light)[:, None]
            labels[idx] = k * 1000 + sh.region
        return values, labels

    def laser_gain(self, hits: Hits, origins: np.ndarray, dirs: np.ndarray) -> np.ndarray:
        """Returned energy factor of every ray: reflectance · |cos incidence| · range fall-off."""
        return self.laser_terms(hits, origins, dirs).gain

    def laser_terms(self, hits: Hits, origins: np.ndarray, dirs: np.ndarray) -> LaserTerms:
        """Reflectance, |cos incidence| and returned energy of every ray (0 on a miss)."""
        n = hits.t_hit.shape[0]
        gain, refl, cos = np.zeros(n), np.zeros(n), np.zeros(n)
        for k, idx, prim, p in self._groups(hits, origins, dirs):
            sh = shade(self.surfaces[k].material, self._uv(k, prim, p), self.tiles, texture=False)
            cos_inc = np.abs(np.sum(self._normals[k][prim] * dirs[idx], axis=1))
            falloff = np.minimum(1.0, (LASER_FULL_ENERGY_RANGE_M / hits.t_hit[idx]) ** 2)
            gain[idx] = sh.reflectance * cos_inc * falloff
            refl[idx] = sh.reflectance
            cos[idx] = cos_inc
        return LaserTerms(gain, refl, cos)

    def _uv(self, k: int, prim: np.ndarray, p: np.ndarray) -> np.ndarray:
        axes = self._axes[k]
        d = p - self.surfaces[k].origin
        if axes.shape[0] == 1:  # explicit sums: a BLAS (N, 3) x (3, 2) product is slow here
            a = axes[0]
            return np.column_stack(
                [d[:, 0] * a[j, 0] + d[:, 1] * a[j, 1] + d[:, 2] * a[j, 2] for j in range(2)]
            )
        return np.einsum("nij,nj->ni", axes[prim], d)


def _triangle_normals(vertices: np.ndarray, triangles: np.ndarray) -> np.ndarray:
    v = np.asarray(vertices, dtype=float)[np.asarray(triangles)]
    n = np.cross(v[:, 1] - v[:, 0], v[:, 2] - v[:, 0])
    return n / np.linalg.norm(n, axis=1, keepdims=True)


def _triangle_axes(normals: np.ndarray) -> np.ndarray:
    """In-plane axes (T, 2, 3) per triangle, anchored to the world axis least along the normal."""
    least = np.argmin(np.abs(normals), axis=1)
    e = np.eye(3)[least]
    t1 = np.cross(normals, e)
    t1 /= np.linalg.norm(t1, axis=1, keepdims=True)
    t2 = np.cross(normals, t1)
    return np.stack([t1, t2], axis=1)

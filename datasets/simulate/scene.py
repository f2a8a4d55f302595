"""A navigation scene: textured triangles, the ray caster over them and where one may drive.

Scenes are built from boxes and prisms (``MeshBuilder``) into one triangle
mesh, so that open3d's primitive ids index the per-triangle texture table
directly.  The same triangles are written as ``groundtruth/world.ply``: the
truth the map stage is checked against is exactly what the sensors saw.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import open3d as o3d
from hybridnav.datasets.simulate.route import Lane, RoadNetwork
from hybridnav.datasets.simulate.texture_tiles import MATERIALS, TILE
from hybridnav.datasets.simulate.textures import SurfaceShader, make_atlas

_BOX_FACES = np.array(
    [
        [0, 2, 3],
        [0, 3, 1],
        [4, 5, 7],
        [4, 7, 6],
        [0, 1, 5],
        [0, 5, 4],
        [2, 6, 7],
        [2, 7, 3],
        [0, 4, 6],
        [0, 6, 2],
        [1, 3, 7],
        [1, 7, 5],
    ]
)
"""Triangles of a box whose corner k has coordinates (k>>2 & 1, k>>1 & 1, k & 1) of (x, y, z)."""


@dataclass
class MeshBuilder:
    """Triangles with, per triangle, a material, an object gain and a texture offset."""

    vertices: list[np.ndarray] = field(default_factory=list)
    triangles: list[np.ndarray] = field(default_factory=list)
    materials: list[np.ndarray] = field(default_factory=list)
    gains: list[np.ndarray] = field(default_factory=list)
    offsets: list[np.ndarray] = field(default_factory=list)
    _count: int = 0

    def _add(
        self,
        verts: np.ndarray,
        tris: np.ndarray,
        material: str,
        gain: float,
        offset: float,
        facing_up: bool = False,
        toward: np.ndarray | None = None,
    ) -> None:
        """Append triangles, turned to face outwards (from the vertices' centre), up, or
        ``toward`` a point."""
        if material not in MATERIALS:
            raise KeyError(material)
        a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
        normals = np.cross(b - a, c - a)
        if facing_up:
            inward = normals[:, 2] < 0.0
        elif toward is not None:
            inward = np.einsum("ij,ij->i", normals, toward - (a + b + c) / 3.0) < 0.0
        else:
            outward = (a + b + c) / 3.0 - verts.mean(axis=0)
            inward = np.einsum("ij,ij->i", normals, outward) < 0.0
        tris = np.where(inward[:, None], tris[:, [0, 2, 1]], tris)
        self.vertices.append(verts)
        self.triangles.append(tris + self._count)
        self._count += verts.shape[0]
        n = tris.shape[0]
        self.materials.append(np.full(n, list(MATERIALS).index(material)))
        self.gains.append(np.full(n, gain))
        self.offsets.append(np.full(n, offset))

    def box(self, lo, hi, material: str, gain: float = 1.0, offset: float = 0.0) -> None:
        """An axis-aligned box from corner ``lo`` to corner ``hi`` (outward-facing triangles)."""
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        k = np.arange(8)
        corners = np.column_stack([(k >> 2) & 1, (k >> 1) & 1, k & 1])
        self._add(lo + corners * (hi - lo), _BOX_FACES, material, gain, offset)

    def prism(
        self,
        x: float,
        y: float,
        radius: float,
        z0: float,
        z1: float,
        material: str,
        gain: float = 1.0,
        sides: int = 8,
    ) -> None:
        """A vertical regular prism (a pole), sides and top cap."""
        ang = 2.0 * np.pi * (np.arange(sides) + 0.5) / sides
        ring = np.column_stack([x + radius * np.cos(ang), y + radius * np.sin(ang)])
        verts = np.vstack(
            [
                np.column_stack([ring, np.full(sides, z0)]),
                np.column_stack([ring, np.full(sides, z1)]),
                [[x, y, z1]],
            ]
        )
        k = np.arange(sides)
        k1 = (k + 1) % sides
        side = np.vstack(
            [np.column_stack([k, k1, k1 + sides]), np.column_stack([k, k1 + sides, k + sides])]
        )
        cap = np.column_stack([k + sides, k1 + sides, np.full(sides, 2 * sides)])
        self._add(verts, np.vstack([side, cap]), material, gain, 0.0)

    def quad_z(self, x0: float, y0: float, x1: float, y1: float, z: float, material: str) -> None:
        """A horizontal rectangle facing up (the ground)."""
        verts = np.array([[x0, y0, z], [x1, y0, z], [x1, y1, z], [x0, y1, z]], float)
        self._add(verts, np.array([[0, 1, 2], [0, 2, 3]]), material, 1.0, 0.0, facing_up=True)

    def panel(
        self,
        corners: np.ndarray,
        toward: np.ndarray,
        material: str,
        gain: float = 1.0,
        offset: float = 0.0,
    ) -> None:
        """A flat quadrilateral (corners in order around it) facing the point ``toward``:
        the walls of a curved tunnel are chains of such panels."""
        corners = np.asarray(corners, float)
        tris = np.array([[0, 1, 2], [0, 2, 3]])
        self._add(corners, tris, material, gain, offset, toward=np.asarray(toward, float))

    def arrays(self) -> tuple[np.ndarray, ...]:
        return (
            np.vstack(self.vertices),
            np.vstack(self.triangles).astype(np.int32),
            np.concatenate(self.materials),
            np.concatenate(self.gains),
            np.concatenate(self.offsets),
        )


def _texture_table(
    verts: np.ndarray,
    tris: np.ndarray,
    materials: np.ndarray,
    gains: np.ndarray,
    offsets: np.ndarray,
    light: Callable[[np.ndarray], np.ndarray],
) -> np.ndarray:
    """One ``SurfaceShader`` column per triangle: texture frame, atlas column, gain, texels/m."""
    a, b, c = verts[tris[:, 0]], verts[tris[:, 1]], verts[tris[:, 2]]
    n = np.cross(b - a, c - a)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    flat = np.abs(n[:, 2]) > 0.7
    eu = np.column_stack([-n[:, 1], n[:, 0], np.zeros(len(n))])
    eu /= np.maximum(np.linalg.norm(eu, axis=1, keepdims=True), 1e-12)
    ev = np.tile([0.0, 0.0, 1.0], (len(n), 1))
    eu[flat], ev[flat] = [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]
    names = list(MATERIALS)
    tpm = np.array([TILE / MATERIALS[names[m]] for m in materials])
    column = np.array([m * (TILE + 2) for m in materials], float)
    table = np.column_stack(
        [
            eu * tpm[:, None],
            offsets * tpm,
            ev * tpm[:, None],
            np.zeros(len(n)),
            column,
            gains * light(n),
            tpm,
        ]
    )
    return table.T.astype(np.float32)


@dataclass(frozen=True)
class LaneFeatures:
    """What breaks the smooth walls of a lane scene, every ``spacing_m`` metres: nothing,
    lamps (above the laser's plane: the camera sees them, the laser does not) or niches
    (recesses down to the floor, which the laser sees: a tunnel's emergency niches, a
    hallway's doorways)."""

    kind: str = "none"
    spacing_m: float = 50.0


@dataclass(frozen=True)
class Scene:
    """Everything the sensors of a navigation session are simulated against."""

    kind: str
    vertices: np.ndarray
    triangles: np.ndarray
    raycaster: o3d.t.geometry.RaycastingScene
    shader: SurfaceShader
    roads: RoadNetwork | Lane
    sky: float
    """Grey level of rays that hit nothing."""
    satellites_visible: bool
    """False underground: no GNSS fix can be simulated."""

    def legacy_mesh(self) -> o3d.geometry.TriangleMesh:
        mesh = o3d.geometry.TriangleMesh()
        mesh.vertices = o3d.utility.Vector3dVector(self.vertices)
        mesh.triangles = o3d.utility.Vector3iVector(self.triangles)
        return mesh

    def write_ply(self, path: Path) -> None:
        """``world.ply``: the scene's triangles (binary PLY, vertices and faces only)."""
        o3d.io.write_triangle_mesh(
            str(path),
            self.legacy_mesh(),
            write_ascii=False,
            write_vertex_normals=False,
            write_vertex_colors=False,
            write_triangle_uvs=False,
            print_progress=False,
        )


def build_scene(
    kind: str,
    rng: np.random.Generator,
    duration_s: float = 60.0,
    features: LaneFeatures | None = None,
) -> Scene:
    """The scene ``kind`` (``urban``, ``corridor`` or one of ``lane_layouts.SHAPES``),
    its layout and textures drawn from ``rng``.  A lane scene (tunnel, hallway) is made
    as long as a drive of ``duration_s`` needs, with ``features`` along its walls.

    One ray is cast at once so that open3d builds the BVH here, not lazily inside
    concurrent casts from several threads.
    """
    from hybridnav.datasets.simulate import lane_layouts, scene_layouts

    if kind in lane_layouts.SHAPES:
        layout = lane_layouts.lane_layout(kind, rng, duration_s, features or LaneFeatures())
    elif kind == "urban":
        layout = scene_layouts.urban(rng)
    elif kind == "corridor":
        layout = scene_layouts.corridor(rng)
    else:
        raise KeyError(kind)
    verts, tris, materials, gains, offsets = layout.mesh.arrays()
    atlas = make_atlas(rng)
    table = _texture_table(verts, tris, materials, gains, offsets, layout.light)
    raycaster = o3d.t.geometry.RaycastingScene()
    raycaster.add_triangles(
        o3d.core.Tensor(verts.astype(np.float32)), o3d.core.Tensor(tris.astype(np.uint32))
    )
    raycaster.cast_rays(o3d.core.Tensor(np.array([[0, 0, 1, 0, 0, -1]], np.float32)))
    return Scene(
        kind=kind,
        vertices=verts,
        triangles=tris,
        raycaster=raycaster,
        shader=SurfaceShader(atlas, table),
        roads=layout.roads,
        sky=layout.sky,
        satellites_visible=layout.satellites_visible,
    )

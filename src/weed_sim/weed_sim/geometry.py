"""Triangle meshes for the scene, built in numpy and drawn in one vertex buffer.

Every vertex carries what the shaders need: world position and normal, albedo, the
leaf-space coordinates (u along the midrib 0..1, v across -1..1) and the shape that
cuts a leaf's outline out of its surface in the fragment shader, a material, and the
instance id that becomes the ground-truth mask.
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

# Materials (shading and procedural texture in the fragment shader).
SOIL, LEAF, STONE, STRAW, BOARD, MARKER = 0, 1, 2, 3, 4, 5
# Leaf outlines (see shape_inside() in scene.frag).
SHAPE_FULL, SHAPE_BLADE, SHAPE_SPINY_LOBED, SHAPE_RUNCINATE, SHAPE_PALMATE, SHAPE_ROUND = 0, 1, 2, 3, 4, 5
NO_INSTANCE = -1

VERTEX_FORMAT = '3f 3f 3f 2f 4f 1f 1f'
VERTEX_ATTRIBUTES = ('in_position', 'in_normal', 'in_albedo', 'in_leaf_uv', 'in_shape', 'in_material', 'in_instance')
_FLOATS_PER_VERTEX = 3 + 3 + 3 + 2 + 4 + 1 + 1


@dataclass
class MeshBuilder:
    """Accumulates mesh parts; `arrays()` gives the interleaved vertices and indices."""

    _vertices: list[np.ndarray] = field(default_factory=list)
    _indices: list[np.ndarray] = field(default_factory=list)
    _count: int = 0

    def add(self, positions: np.ndarray, normals: np.ndarray, triangles: np.ndarray, *, albedo, material: int,
            instance: int = NO_INSTANCE, leaf_uv: np.ndarray | None = None, shape=(SHAPE_FULL, 0, 0, 0)) -> None:
        n = len(positions)
        vertex = np.empty((n, _FLOATS_PER_VERTEX), np.float32)
        vertex[:, 0:3] = positions
        norms = np.linalg.norm(normals, axis=1, keepdims=True)
        vertex[:, 3:6] = normals / np.maximum(norms, 1e-12)
        vertex[:, 6:9] = np.broadcast_to(np.asarray(albedo, np.float32), (n, 3))
        vertex[:, 9:11] = 0.0 if leaf_uv is None else leaf_uv
        vertex[:, 11:15] = np.broadcast_to(np.asarray(shape, np.float32), (n, 4))
        vertex[:, 15] = material
        vertex[:, 16] = instance
        self._vertices.append(vertex)
        self._indices.append(np.asarray(triangles, np.int32) + self._count)
        self._count += n

    def arrays(self) -> tuple[np.ndarray, np.ndarray]:
        return np.concatenate(self._vertices), np.concatenate(self._indices)


def grid_triangles(nu: int, nv: int) -> np.ndarray:
    """Two triangles per cell of an (nu+1) x (nv+1) vertex grid, row-major in u."""
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing='ij')
    a = (i * (nv + 1) + j).ravel()
    b, c, d = a + 1, a + nv + 1, a + nv + 2
    return np.concatenate([np.stack([a, c, b], 1), np.stack([b, c, d], 1)])


def surface_normals(points: np.ndarray) -> np.ndarray:
    """Normals of a parametric surface sampled on a (nu+1, nv+1, 3) grid, facing +up-ish."""
    du = np.gradient(points, axis=0)
    dv = np.gradient(points, axis=1)
    normals = np.cross(du, dv)
    flip = normals[..., 2:3] < 0
    return np.where(flip, -normals, normals).reshape(-1, 3)


def leaf(builder: MeshBuilder, base: np.ndarray, *, yaw: float, pitch: float, length: float, width: float,
         bend: float, cup: float, shape, albedo, instance: int, nu: int = 10, nv: int = 4) -> None:
    """A bent, cupped leaf surface whose outline the fragment shader cuts by `shape`."""
    u = np.linspace(0.0, 1.0, nu + 1)[:, None]
    v = np.linspace(-1.0, 1.0, nv + 1)[None, :]
    forward = np.array([np.cos(yaw) * np.cos(pitch), np.sin(yaw) * np.cos(pitch), np.sin(pitch)])
    side = np.array([-np.sin(yaw), np.cos(yaw), 0.0])
    up = np.cross(forward, side)
    along = u * length
    across = v * width
    lift = bend * length * u ** 2 + cup * width * v ** 2
    points = (base[None, None, :] + along[..., None] * forward + across[..., None] * side + lift[..., None] * up)
    uv = np.stack(np.broadcast_arrays(u, v), axis=-1).reshape(-1, 2)
    builder.add(points.reshape(-1, 3), surface_normals(points), grid_triangles(nu, nv), albedo=albedo,
                material=LEAF, instance=instance, leaf_uv=uv, shape=shape)


def ribbon(builder: MeshBuilder, path: np.ndarray, width: float, *, albedo, material: int, instance: int) -> None:
    """A flat strip of `width` along a polyline (stems, petioles, straw)."""
    direction = np.gradient(path, axis=0)
    side = np.cross(direction, [0.0, 0.0, 1.0])
    side_norm = np.linalg.norm(side, axis=1, keepdims=True)
    side = np.where(side_norm > 1e-9, side / np.maximum(side_norm, 1e-12), [1.0, 0.0, 0.0])
    points = np.stack([path - side * width / 2, path + side * width / 2], axis=1)
    builder.add(points.reshape(-1, 3), surface_normals(points), grid_triangles(len(path) - 1, 1),
                albedo=albedo, material=material, instance=instance)


def ellipsoid(builder: MeshBuilder, center: np.ndarray, radii: np.ndarray, yaw: float, *, albedo, material: int,
              instance: int, segments: int = 14, rings: int = 8) -> None:
    theta = np.linspace(0.0, np.pi, rings + 1)[:, None]
    phi = np.linspace(0.0, 2 * np.pi, segments + 1)[None, :]
    unit = np.stack([np.sin(theta) * np.cos(phi), np.sin(theta) * np.sin(phi), np.cos(theta) * np.ones_like(phi)], -1)
    c, s = np.cos(yaw), np.sin(yaw)
    rotation = np.array([[c, -s, 0], [s, c, 0], [0, 0, 1]])
    points = (unit * radii) @ rotation.T + center
    normals = (unit / radii) @ rotation.T
    builder.add(points.reshape(-1, 3), normals.reshape(-1, 3), grid_triangles(rings, segments),
                albedo=albedo, material=material, instance=instance)


def disc(builder: MeshBuilder, center: np.ndarray, radius: float, *, albedo, material: int, instance: int,
         segments: int = 24) -> None:
    angles = np.linspace(0, 2 * np.pi, segments, endpoint=False)
    rim = center + radius * np.stack([np.cos(angles), np.sin(angles), np.zeros(segments)], 1)
    points = np.vstack([center, rim])
    triangles = np.stack([np.zeros(segments, int), 1 + np.arange(segments), 1 + (np.arange(segments) + 1) % segments],
                         1)
    builder.add(points, np.tile([0.0, 0.0, 1.0], (segments + 1, 1)), triangles, albedo=albedo, material=material,
                instance=instance)

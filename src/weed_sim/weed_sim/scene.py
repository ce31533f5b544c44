"""Scenes: ground with relief and texture, plants, distractors, lighting, from a seed."""
from __future__ import annotations

from dataclasses import dataclass, field
import math

import cv2
import numpy as np

from weed_sim import geometry as g
from weed_sim.camera import StereoCamera
from weed_sim.plants import class_label, CLASS_NAMES, CROP_CLASS, GENERATORS, PlantSpec

SCENE_KINDS = ('single', 'mixed', 'many', 'border')
LIGHTING_NAMES = ('sunny', 'overcast', 'rainy', 'night')


@dataclass(frozen=True)
class Lighting:
    name: str
    sun_direction: tuple[float, float, float]
    sun_colour: tuple[float, float, float]
    ambient: tuple[float, float, float]
    shadows: bool
    wet: float
    lamp: bool
    lamp_colour: tuple[float, float, float] = (0.0, 0.0, 0.0)
    white_balance_error: tuple[float, float, float] = (1.0, 1.0, 1.0)

    @property
    def illuminant(self) -> np.ndarray:
        """Colour of the light falling on the scene, which the camera's white balance removes."""
        colour = np.asarray(self.lamp_colour if self.lamp else np.add(self.sun_colour, self.ambient), float)
        return colour / colour.max()


def make_lighting(name: str, rng: np.random.Generator) -> Lighting:
    """The paper's four conditions: sunny (hard shadows), overcast, rainy (wet), night (lamp)."""
    if name not in LIGHTING_NAMES:
        raise ValueError(f"unknown lighting '{name}' (choose from {', '.join(LIGHTING_NAMES)})")
    elevation = rng.uniform(0.6, 1.2)
    azimuth = rng.uniform(0, 2 * math.pi)
    sun = (math.cos(elevation) * math.cos(azimuth), math.cos(elevation) * math.sin(azimuth), math.sin(elevation))
    tint = tuple(rng.uniform(0.94, 1.06, 3))
    if name == 'sunny':
        return Lighting(name, sun, (3.0, 2.85, 2.6), (0.75, 0.82, 0.95), True, 0.0, False, white_balance_error=tint)
    if name == 'overcast':
        return Lighting(name, (0.0, 0.0, 1.0), (0.55, 0.58, 0.62), (0.75, 0.80, 0.88), False, 0.0, False,
                        white_balance_error=tint)
    if name == 'rainy':
        return Lighting(name, (0.2, 0.1, 0.97), (0.45, 0.47, 0.52), (0.55, 0.60, 0.68), False, rng.uniform(0.7, 1.0),
                        False, white_balance_error=tint)
    return Lighting(name, (0.0, 0.0, 1.0), (0.0, 0.0, 0.0), (0.01, 0.01, 0.015), False, 0.0, True,
                    lamp_colour=(0.05, 0.045, 0.034), white_balance_error=tint)


@dataclass
class Ground:
    """A height field z(x, y) on a regular grid over [x0, x1] x [y0, y1]."""

    x0: float
    x1: float
    y0: float
    y1: float
    heights: np.ndarray  # (ny, nx)

    def height_at(self, x: np.ndarray | float, y: np.ndarray | float) -> np.ndarray:
        ny, nx = self.heights.shape
        fx = np.clip((np.asarray(x) - self.x0) / (self.x1 - self.x0) * (nx - 1), 0, nx - 1.001)
        fy = np.clip((np.asarray(y) - self.y0) / (self.y1 - self.y0) * (ny - 1), 0, ny - 1.001)
        ix, iy = fx.astype(int), fy.astype(int)
        tx, ty = fx - ix, fy - iy
        h = self.heights
        return ((h[iy, ix] * (1 - tx) + h[iy, ix + 1] * tx) * (1 - ty)
                + (h[iy + 1, ix] * (1 - tx) + h[iy + 1, ix + 1] * tx) * ty)

    def add_to(self, builder: g.MeshBuilder, columns: tuple[int, int] | None = None) -> None:
        """Add the soil's mesh; `columns` (first, last grid column) adds only that strip of it.

        A strip's normals are the whole field's, so strips side by side shade as one surface.
        """
        ny, nx = self.heights.shape
        xs = np.linspace(self.x0, self.x1, nx)
        ys = np.linspace(self.y0, self.y1, ny)
        gx, gy = np.meshgrid(xs, ys)
        points = np.stack([gx, gy, self.heights], -1).transpose(1, 0, 2)  # (nx, ny, 3): u along x
        first, last = (0, nx - 1) if columns is None else columns
        normals = g.surface_normals(points).reshape(nx, ny, 3)[first:last + 1]
        builder.add(points[first:last + 1].reshape(-1, 3), normals.reshape(-1, 3),
                    g.grid_triangles(last - first, ny - 1), albedo=(0, 0, 0), material=g.SOIL)


def smooth_noise(rng: np.random.Generator, shape: tuple[int, int], cells: int) -> np.ndarray:
    """Band-limited noise in [-1, 1]: random values on a coarse grid, upsampled smoothly."""
    coarse = rng.uniform(-1, 1, (max(2, cells * shape[0] // max(shape)) + 3, cells + 3)).astype(np.float32)
    return cv2.resize(coarse, (shape[1], shape[0]), interpolation=cv2.INTER_CUBIC)


def make_ground(rng: np.random.Generator, bounds: tuple[float, float, float, float],
                resolution: tuple[int, int] = (180, 120), feature_scale: float = 1.0) -> Ground:
    """Soil relief: gentle undulation, fine roughness, and clods of a few centimetres.

    The noise's cells span the longer side; a ground `feature_scale` times as long as a view's (with
    that many times the resolution) gets as many times the cells, so its relief keeps the same detail.
    """
    x0, x1, y0, y1 = bounds
    nx, ny = resolution
    undulation, roughness, grain = (int(round(cells * feature_scale)) for cells in (4, 40, 120))
    heights = (0.006 * smooth_noise(rng, (ny, nx), undulation) + 0.0015 * smooth_noise(rng, (ny, nx), roughness)
               + 0.0006 * smooth_noise(rng, (ny, nx), grain))
    gx, gy = np.meshgrid(np.linspace(x0, x1, nx), np.linspace(y0, y1, ny))
    area = (x1 - x0) * (y1 - y0)
    for _ in range(int(rng.integers(10, 40) * max(area / 0.25, 0.3))):
        cx, cy = rng.uniform(x0, x1), rng.uniform(y0, y1)
        radius = rng.uniform(0.004, 0.02)
        heights += rng.uniform(0.3, 0.8) * radius * np.exp(-((gx - cx) ** 2 + (gy - cy) ** 2)
                                                           / (2 * (radius / 1.6) ** 2))
    return Ground(x0, x1, y0, y1, heights.astype(np.float64))


@dataclass(frozen=True)
class PlacedPlant:
    instance: int
    class_id: int           # 0..5 weed classes, -1 crop seedling
    label: str
    reference_world: np.ndarray  # base centre on the ground, world frame

    @property
    def is_weed(self) -> bool:
        return self.class_id != CROP_CLASS


@dataclass
class Scene:
    vertices: np.ndarray
    indices: np.ndarray
    plants: list[PlacedPlant]
    ground: Ground
    lighting: Lighting
    soil_colour: tuple[float, float, float]
    soil: tuple[float, float, float, float]
    texture_seed: tuple[float, float]
    markers: np.ndarray = field(default_factory=lambda: np.zeros((0, 3)))  # board targets, world frame
    distractor_instances: list[int] = field(default_factory=list)

    @property
    def triangle_count(self) -> int:
        return len(self.indices)


def _soil_look(rng: np.random.Generator) -> tuple[tuple[float, float, float], tuple[float, float, float, float]]:
    base = np.array([0.30, 0.245, 0.19]) * rng.uniform(0.6, 1.2) * rng.uniform(0.92, 1.08, 3)
    return tuple(np.clip(base, 0.05, 0.6)), (rng.uniform(0.05, 0.35), rng.uniform(0.0, 1.0) ** 2,
                                             rng.uniform(0.0, 0.6), 1.0)


def _add_distractors(builder: g.MeshBuilder, rng: np.random.Generator, ground: Ground, area_bounds,
                     first_instance: int) -> list[int]:
    x0, x1, y0, y1 = area_bounds
    instances = []
    instance = first_instance
    for _ in range(int(rng.integers(3, 15))):  # stones, half buried
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        radii = rng.uniform(0.004, 0.02) * np.array([1.0, rng.uniform(0.6, 1.0), rng.uniform(0.4, 0.7)])
        centre = np.array([x, y, float(ground.height_at(x, y)) - radii[2] * 0.3])
        grey = rng.uniform(0.25, 0.6) * np.array([1.0, rng.uniform(0.9, 1.0), rng.uniform(0.8, 1.0)])
        g.ellipsoid(builder, centre, radii, rng.uniform(0, math.pi), albedo=grey, material=g.STONE, instance=instance)
        instances.append(instance)
        instance += 1
    for _ in range(int(rng.integers(2, 10))):  # straw, lying on the soil
        x, y = rng.uniform(x0, x1), rng.uniform(y0, y1)
        length, yaw = rng.uniform(0.03, 0.12), rng.uniform(0, math.pi)
        t = np.linspace(-0.5, 0.5, 6)[:, None] * length
        path = np.hstack([x + np.cos(yaw) * t, y + np.sin(yaw) * t, np.zeros_like(t)])
        path[:, 2] = ground.height_at(path[:, 0], path[:, 1]) + 0.0015
        g.ribbon(builder, path, rng.uniform(0.002, 0.004), albedo=np.array([0.62, 0.52, 0.30]) * rng.uniform(0.8, 1.2),
                 material=g.STRAW, instance=instance)
        instances.append(instance)
        instance += 1
    return instances


def add_plant(builder: g.MeshBuilder, rng: np.random.Generator, camera: StereoCamera, class_id: int,
              base: np.ndarray, instance: int) -> PlacedPlant:
    """A plant of `class_id` growing at `base` (world, on the ground), its size drawn for the camera's height."""
    spec = PlantSpec(class_id, base, stage=float(rng.uniform(0.5, 1.5) * min(1.0, camera.height_m / 0.3) ** 0.3),
                     yaw=float(rng.uniform(0, 2 * math.pi)))
    GENERATORS[class_id](builder, spec, rng, instance)
    return PlacedPlant(instance, class_id, class_label(class_id), base)


def pixel_to_ground(camera: StereoCamera, u: float, v: float, ground_z: float = 0.0) -> np.ndarray:
    ray = camera.rotation_world_from_camera() @ camera.stereo.ray(u, v)
    origin = camera.position()
    return origin + ray * (ground_z - origin[2]) / ray[2]


def generate_scene(seed: int | list[int], camera: StereoCamera, *, kind: str = 'mixed', lighting: str = 'overcast',
                   classes: tuple[int, ...] | None = None, extent_x: float = 0.0) -> Scene:
    """A random field scene seen by `camera`; the same arguments give the same scene.

    `extent_x` lengthens the ground along x (a conveyor belt that moves under the camera).
    """
    if kind not in SCENE_KINDS:
        raise ValueError(f"unknown scene kind '{kind}' (choose from {', '.join(SCENE_KINDS)})")
    rng = np.random.default_rng(seed)
    x0, x1, y0, y1 = camera.ground_footprint()
    x0 -= extent_x
    ground = make_ground(rng, (x0, x1, y0, y1))
    builder = g.MeshBuilder()
    ground.add_to(builder)
    classes = tuple(range(len(CLASS_NAMES))) if classes is None else classes
    count = {'single': 1, 'mixed': int(rng.integers(3, 7)), 'many': int(rng.integers(10, 22)),
             'border': int(rng.integers(3, 7))}[kind]
    plants: list[PlacedPlant] = []
    margin = 0.12 if kind != 'border' else -0.05
    specs = [(int(rng.choice(classes)), False) for _ in range(count)]
    specs += [(CROP_CLASS, False) for _ in range(int(rng.integers(0, 4)))]
    width, height = camera.stereo.width, camera.stereo.height
    view_width = pixel_to_ground(camera, width, 0)[0] - pixel_to_ground(camera, 0, 0)[0]
    upstream = int(round(extent_x / max(view_width, 1e-6) * count))
    specs += [(int(rng.choice(classes)), True) for _ in range(upstream)]  # on the belt, still to come
    for index, (class_id, coming) in enumerate(specs):
        if kind == 'border' and index < 2:  # straddle the left or right image edge
            u = rng.choice([0.0, width - 1.0]) + rng.normal(0, width * 0.02)
        else:
            u = rng.uniform(margin, 1 - margin) * width
        v = rng.uniform(max(margin, 0.08), 1 - max(margin, 0.08)) * height
        point = pixel_to_ground(camera, u, v)
        if coming:
            point[0] -= rng.uniform(0.0, extent_x)
        base = np.array([point[0], point[1], float(ground.height_at(point[0], point[1]))])
        plants.append(add_plant(builder, rng, camera, class_id, base, index))
    distractors = _add_distractors(builder, rng, ground, (x0, x1, y0, y1), len(plants))
    vertices, indices = builder.arrays()
    soil_colour, soil = _soil_look(rng)
    return Scene(vertices, indices, plants, ground, make_lighting(lighting, rng), soil_colour, soil,
                 tuple(rng.uniform(0, 1000, 2)), distractor_instances=distractors)


def generate_board(seed: int, camera: StereoCamera, *, rows: int = 4, columns: int = 5, pitch: float = 0.03,
                   board_height: float = 0.0, lighting: str = 'overcast') -> Scene:
    """A flat white board with black target dots at known coordinates (Table 11)."""
    rng = np.random.default_rng(seed)
    bounds = camera.ground_footprint()
    ground = make_ground(rng, bounds)
    builder = g.MeshBuilder()
    ground.add_to(builder)
    width, height = (columns + 1) * pitch, (rows + 1) * pitch
    top = max(float(ground.heights.max()), 0.0) + 0.002 + board_height
    corners = np.array([[-width / 2, -height / 2], [width / 2, -height / 2], [-width / 2, height / 2],
                        [width / 2, height / 2]])
    board = np.column_stack([corners, np.full(4, top)])
    builder.add(board, np.tile([0.0, 0.0, 1.0], (4, 1)), np.array([[0, 1, 2], [1, 3, 2]]), albedo=(0.85, 0.85, 0.82),
                material=g.BOARD, instance=1000)
    xs = (np.arange(columns) - (columns - 1) / 2) * pitch
    ys = (np.arange(rows) - (rows - 1) / 2) * pitch
    markers = np.array([[x, y, top + 0.0002] for y in ys for x in xs])
    for k, marker in enumerate(markers):
        g.disc(builder, marker, 0.004, albedo=(0.03, 0.03, 0.03), material=g.MARKER, instance=2000 + k)
    vertices, indices = builder.arrays()
    soil_colour, soil = _soil_look(rng)
    return Scene(vertices, indices, [], ground, make_lighting(lighting, rng), soil_colour, soil,
                 tuple(rng.uniform(0, 1000, 2)), markers=markers)

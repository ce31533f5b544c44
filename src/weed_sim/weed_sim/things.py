"""Random textured things in front of a textured background: a stereo set for learned stereo to generalise.

In the manner of SceneFlow's FlyingThings: what a network should learn from it is matching, not a
domain. Each scene is spheres, boxes, cylinders, thin rods and leaf-shaped plates at random depths,
sizes and orientations, each with its own procedural texture (value noise at several scales, stripes,
checks, blobs, near-flat colour), in front of a slanted textured background plane, under one random
directional light. Both views are ray-cast on their own (a rectified pair: the right camera sits the
baseline along +x), so occlusions are exact and the left view's disparity is `fx * baseline / z` at
every pixel centre. Supersampled images, sensor noise per view. Deterministic per seed, no OpenGL.

Scene units: the baseline is 1, so a surface at depth z has disparity fx / z pixels. The background's
disparity is 1 px to a sixteenth of the largest, the things' centres lie in front of it up to the
largest, MAX_DISPARITY_WIDTHS of the image width (160 px at 640).
"""
from __future__ import annotations

from dataclasses import dataclass
import math

import cv2
import numpy as np

MAX_DISPARITY_WIDTHS = 0.25
TEXTURE_SIZE = 256
SHAPES = ('sphere', 'box', 'cylinder', 'rod', 'leaf')


@dataclass(frozen=True)
class ThingsFrame:
    """A rendered pair (HxWx3 RGB uint8) and the left view's disparity (HxW float32 px, 0 = unknown)."""

    left: np.ndarray
    right: np.ndarray
    disparity: np.ndarray


@dataclass(frozen=True)
class Hit:
    """Where rays met one surface: depth along z (inf = missed), unit normal, texture coordinates."""

    z: np.ndarray
    normal: np.ndarray
    uv: np.ndarray


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([[1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
                     [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
                     [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)]])


class Thing:
    """One shape at `centre` with axes `rotation` (columns) and size `size` (3 half-extents or radius/height)."""

    def __init__(self, shape: str, centre: np.ndarray, rotation: np.ndarray, size: np.ndarray,
                 texture: np.ndarray, texture_scale: float) -> None:
        self.shape, self.centre, self.rotation, self.size = shape, centre, rotation, size
        self.texture, self.texture_scale = texture, texture_scale
        self.bounding_radius = float(np.linalg.norm(size))

    def intersect(self, origin: np.ndarray, rays: np.ndarray) -> Hit:
        """The nearest hit in front of `origin` along each ray (N x 3, z component 1)."""
        o = self.rotation.T @ (origin - self.centre)
        d = rays @ self.rotation                # the rays in the thing's own frame
        t, normal, uv = getattr(self, f'_{"cylinder" if self.shape == "rod" else self.shape}')(o, d)
        t = np.where(t > 1e-9, t, np.inf)
        world_normal = normal @ self.rotation.T
        facing = np.einsum('ij,ij->i', world_normal, rays) > 0
        world_normal[facing] *= -1.0           # lit from the side the camera sees
        return Hit(t * rays[:, 2], world_normal, uv)

    def _sphere(self, o, d):
        r = self.size[0]
        a, b, c = np.einsum('ij,ij->i', d, d), d @ o, o @ o - r * r
        disc = b * b - a * c
        t = np.where(disc >= 0, (-b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
        p = o + d * np.where(np.isfinite(t), t, 0)[:, None]
        n = p / r
        uv = np.stack([np.arctan2(n[:, 1], n[:, 0]) * r, np.arcsin(np.clip(n[:, 2], -1, 1)) * r], 1)
        return t, n, uv

    def _box(self, o, d):
        with np.errstate(divide='ignore', invalid='ignore'):
            t1, t2 = (-self.size - o) / d, (self.size - o) / d
        near, far = np.minimum(t1, t2), np.maximum(t1, t2)
        near = np.nan_to_num(near, nan=-np.inf)
        far = np.nan_to_num(far, nan=np.inf)
        t_near, t_far = near.max(1), far.min(1)
        axis = near.argmax(1)
        t = np.where((t_far >= t_near) & (t_far > 0), t_near, np.inf)
        p = o + d * np.where(np.isfinite(t), t, 0)[:, None]
        n = np.zeros_like(p)
        n[np.arange(len(p)), axis] = np.sign(p[np.arange(len(p)), axis])
        others = np.array([[1, 2], [0, 2], [0, 1]])[axis]
        uv = np.take_along_axis(p, others, 1)
        return t, n, uv

    def _cylinder(self, o, d):
        r, h = self.size[0], self.size[2]
        a = d[:, 0] ** 2 + d[:, 1] ** 2
        b = o[0] * d[:, 0] + o[1] * d[:, 1]
        c = o[0] ** 2 + o[1] ** 2 - r * r
        disc = b * b - a * c
        with np.errstate(divide='ignore', invalid='ignore'):
            side = np.where((disc >= 0) & (a > 0), (-b - np.sqrt(np.maximum(disc, 0))) / a, np.inf)
            side_z = o[2] + side * d[:, 2]
            side = np.where(np.abs(side_z) <= h, side, np.inf)
            caps = np.stack([(h - o[2]) / d[:, 2], (-h - o[2]) / d[:, 2]], 1)
        caps = np.where(caps > 0, caps, np.inf)
        cap_xy = o[None, None, :2] + caps[..., None] * d[:, None, :2]
        caps = np.where((cap_xy ** 2).sum(-1) <= r * r, caps, np.inf)
        cap = caps.min(1)
        t = np.minimum(side, cap)
        p = o + d * np.where(np.isfinite(t), t, 0)[:, None]
        on_side = side <= cap
        n = np.where(on_side[:, None], np.stack([p[:, 0] / r, p[:, 1] / r, np.zeros(len(p))], 1),
                     np.stack([np.zeros(len(p)), np.zeros(len(p)), np.sign(p[:, 2])], 1))
        uv = np.where(on_side[:, None], np.stack([np.arctan2(p[:, 1], p[:, 0]) * r, p[:, 2]], 1), p[:, :2])
        return t, n, uv

    def _leaf(self, o, d):
        """A flat plate in the thing's x-y plane, lens-shaped: |y| <= w (1 - (x / l)^2)."""
        length, width = self.size[0], self.size[1]
        with np.errstate(divide='ignore', invalid='ignore'):
            t = -o[2] / d[:, 2]
        p = o + d * np.nan_to_num(t, nan=0.0, posinf=0.0, neginf=0.0)[:, None]
        inside = (np.abs(p[:, 0]) <= length) & (np.abs(p[:, 1]) <= width * (1 - (p[:, 0] / length) ** 2))
        t = np.where(inside, t, np.inf)
        n = np.tile([0.0, 0.0, 1.0], (len(p), 1))
        return t, n, p[:, :2]


def procedural_texture(rng: np.random.Generator, size: int = TEXTURE_SIZE) -> np.ndarray:
    """A size x size x 3 float32 texture in 0..1 that tiles seamlessly: two random colours mixed by a pattern."""
    def noise(cells: int) -> np.ndarray:   # value noise that wraps: a random grid upsampled periodically
        grid = rng.random((cells, cells)).astype(np.float32)
        tiled = np.tile(grid, (3, 3))
        big = cv2.resize(tiled, (3 * size, 3 * size), interpolation=cv2.INTER_CUBIC)
        return big[size:2 * size, size:2 * size]

    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / size
    kind = rng.choice(['noise', 'stripes', 'checks', 'blobs', 'flat'], p=[0.4, 0.15, 0.15, 0.2, 0.1])
    if kind == 'noise':
        octaves = [noise(2 ** k) * 0.5 ** (i * rng.uniform(0.3, 1.0)) for i, k in enumerate(range(2, 8))]
        pattern = sum(octaves)
    elif kind == 'stripes':
        fx, fy = rng.integers(-12, 13, size=2)
        pattern = 0.5 + 0.5 * np.sin(2 * math.pi * (fx * x + fy * y + 0.3 * noise(8)))
    elif kind == 'checks':
        n = int(rng.integers(2, 13))
        pattern = ((np.floor(x * n) + np.floor(y * n)) % 2).astype(np.float32) + 0.3 * noise(32)
    elif kind == 'blobs':
        pattern = np.zeros((size, size), np.float32)
        for _ in range(int(rng.integers(10, 80))):
            cx, cy, r = rng.integers(0, size), rng.integers(0, size), int(rng.integers(3, size // 6))
            for dx in (-size, 0, size):     # drawn three times across so it wraps
                for dy in (-size, 0, size):
                    cv2.circle(pattern, (int(cx + dx), int(cy + dy)), r, float(rng.random()), -1, cv2.LINE_AA)
        pattern += 0.2 * noise(64)
    else:
        pattern = 0.15 * noise(4)
    pattern = (pattern - pattern.min()) / max(float(np.ptp(pattern)), 1e-6)
    if rng.random() < 0.5:      # vivid colours, or near greys as most real surfaces are
        low, high = rng.random(3), rng.random(3)
    else:
        low, high = (np.clip(rng.random() + rng.normal(0, 0.08, 3), 0, 1) for _ in range(2))
    return (low + pattern[..., None] * (high - low)).astype(np.float32)


def _sample(texture: np.ndarray, uv: np.ndarray, scale: float) -> np.ndarray:
    """Bilinear, wrapping lookups of `texture` at texture coordinates `uv` (scene units times `scale` texels)."""
    texels = (uv * scale) % TEXTURE_SIZE
    low = np.floor(texels).astype(np.int64)
    fraction = (texels - low).astype(np.float32)
    x0, y0 = low[:, 0] % TEXTURE_SIZE, low[:, 1] % TEXTURE_SIZE
    x1, y1 = (x0 + 1) % TEXTURE_SIZE, (y0 + 1) % TEXTURE_SIZE
    fx, fy = fraction[:, :1], fraction[:, 1:]
    top = texture[y0, x0] * (1 - fx) + texture[y0, x1] * fx
    bottom = texture[y1, x0] * (1 - fx) + texture[y1, x1] * fx
    return top * (1 - fy) + bottom * fy


def random_things(rng: np.random.Generator, fx: float, width: int, height: int) -> list[Thing]:
    """The background plate (first) and 6-20 things, every one at a random disparity within view."""
    high = MAX_DISPARITY_WIDTHS * width
    background_disparity = rng.uniform(1.0, max(high / 16, 1.5))
    z_back = fx / background_disparity
    # A huge lens-shaped plate, slanted up to 0.6 rad, covers the view: half-axes several view footprints.
    span = 4 * z_back * max(width, height) / fx
    things = [Thing('leaf', np.array([0.0, 0.0, z_back]), _small_tilt(rng, 0.6), np.array([span, span, 0.0]),
                    procedural_texture(rng), rng.uniform(0.5, 4.0) * TEXTURE_SIZE / (z_back * width / fx))]
    for _ in range(int(rng.integers(6, 21))):
        shape = str(rng.choice(SHAPES, p=[0.25, 0.25, 0.15, 0.1, 0.25]))
        disparity = rng.uniform(background_disparity + 2.0, high)
        z = fx / disparity
        # Anywhere in the view (a little beyond its borders too), at an angular size of 3-30 % of its width.
        u, v = rng.uniform(-0.1, 1.1) * width, rng.uniform(-0.1, 1.1) * height
        centre = np.array([(u - width / 2) * z / fx, (v - height / 2) * z / fx, z])
        extent = z * width / fx * rng.uniform(0.03, 0.3)
        if shape == 'sphere':
            size = np.array([extent, extent, extent]) * 0.6
        elif shape == 'box':
            size = extent * rng.uniform(0.2, 1.0, size=3)
        elif shape == 'cylinder':
            size = np.array([extent * rng.uniform(0.15, 0.6), 0.0, extent])
        elif shape == 'rod':
            size = np.array([extent * rng.uniform(0.01, 0.05), 0.0, extent * rng.uniform(1.0, 3.0)])
        else:
            size = np.array([extent, extent * rng.uniform(0.15, 0.6), 0.0])
        size = np.minimum(size, 0.8 * z)      # nothing reaches behind the camera
        things.append(Thing(shape, centre, _rotation(rng), size, procedural_texture(rng),
                            rng.uniform(0.5, 3.0) * TEXTURE_SIZE / max(extent, 1e-6)))
    return things


def _small_tilt(rng: np.random.Generator, max_angle: float) -> np.ndarray:
    axis = np.array([rng.normal(), rng.normal(), 0.0])
    axis /= np.linalg.norm(axis)
    angle = rng.uniform(0, max_angle)
    k = np.array([[0, -axis[2], axis[1]], [axis[2], 0, -axis[0]], [-axis[1], axis[0], 0]])
    return np.eye(3) + math.sin(angle) * k + (1 - math.cos(angle)) * k @ k


def _window(thing: Thing, origin: np.ndarray, xs: np.ndarray, ys: np.ndarray) -> tuple[slice, slice]:
    """The rows and columns of a ray grid (normalised coordinates xs, ys, increasing) the thing can cover."""
    c = thing.centre - origin
    r = thing.bounding_radius
    if c[2] - r <= 1e-6:                       # reaches the camera's plane: anywhere
        return slice(None), slice(None)
    near, far = c[2] - r, c[2] + r
    bounds = []
    for k, grid in ((1, ys), (0, xs)):
        ratios = [(c[k] + sign * r) / z for sign in (-1, 1) for z in (near, far)]
        bounds.append(slice(int(np.searchsorted(grid, min(ratios))), int(np.searchsorted(grid, max(ratios))) + 1))
    return bounds[0], bounds[1]


def cast(things: list[Thing], origin: np.ndarray, rays: np.ndarray, light: np.ndarray, ambient: float,
         shade: bool = True) -> tuple[np.ndarray, np.ndarray]:
    """Each ray's nearest depth (HxW, inf = nothing) and its colour (HxWx3, 0..1; black unless shaded).

    rays: an HxWx3 grid of directions (z 1) whose x grows along rows and y down columns; each thing is
    cast only over the grid window its bounding sphere can cover.
    """
    depth = np.full(rays.shape[:2], np.inf)
    colour = np.zeros((*rays.shape[:2], 3), np.float32)
    xs, ys = rays[0, :, 0], rays[:, 0, 1]
    for thing in things:
        rows, columns = _window(thing, origin, xs, ys)
        block = rays[rows, columns]
        if block.size == 0:
            continue
        hit = thing.intersect(origin, block.reshape(-1, 3))
        z = hit.z.reshape(block.shape[:2])
        nearer = z < depth[rows, columns]
        if not nearer.any():
            continue
        depth[rows, columns] = np.where(nearer, z, depth[rows, columns])
        if shade:
            flat = nearer.ravel()
            lambert = np.clip(hit.normal[flat] @ light, 0.0, 1.0)
            albedo = _sample(thing.texture, hit.uv[flat], thing.texture_scale)
            window = colour[rows, columns]
            window[nearer] = albedo * (ambient + (1 - ambient) * lambert)[:, None]
            colour[rows, columns] = window
    return depth, colour


def render_things(seed: int | list[int], width: int = 640, height: int = 400, supersample: int = 2) -> ThingsFrame:
    """Scene `seed` (an int or SeedSequence entropy words) as a rectified pair with the left view's disparity."""
    rng = np.random.default_rng(seed)
    fx = width * rng.uniform(0.5, 1.2)
    things = random_things(rng, fx, width, height)
    light = np.array([rng.uniform(-1, 1), rng.uniform(-1, 1), -rng.uniform(0.3, 1.0)])
    light /= np.linalg.norm(light)
    ambient = rng.uniform(0.15, 0.6)
    gain = rng.uniform(0.6, 1.2) * rng.uniform(0.85, 1.15, size=3)
    s = supersample
    v, u = np.mgrid[0:height * s, 0:width * s].astype(np.float64)
    rays = np.stack([((u + 0.5) / s - 0.5 - width / 2) / fx, ((v + 0.5) / s - 0.5 - height / 2) / fx,
                     np.ones_like(u)], -1)
    views = []
    for x in (0.0, 1.0):        # left, then right: the baseline is the unit
        _, colour = cast(things, np.array([x, 0.0, 0.0]), rays, light, ambient)
        image = colour.reshape(height, s, width, s, 3).mean((1, 3)) * gain
        image = image * 255.0 + rng.normal(0.0, rng.uniform(0.5, 4.0), image.shape)
        views.append(np.clip(image, 0, 255).astype(np.uint8))
    v, u = np.mgrid[0:height, 0:width].astype(np.float64)
    centres = np.stack([(u - width / 2) / fx, (v - height / 2) / fx, np.ones_like(u)], -1)
    depth, _ = cast(things, np.zeros(3), centres, light, ambient, shade=False)
    disparity = np.where(np.isfinite(depth), fx / depth, 0.0).astype(np.float32)
    return ThingsFrame(views[0], views[1], disparity)


def render_things_star(job: tuple) -> ThingsFrame:
    """render_things(*job), for a process pool's map."""
    return render_things(*job)

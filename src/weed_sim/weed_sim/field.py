"""A field bed from a seed: crop rows and weeds on a strip of soil that moves under the camera.

The bed is a strip of field along world x, as wide as the camera's ground footprint and as long as
the footprint plus the stretch that moves into view during a run (`speed_m_s * duration_s`). The bed
moves along +x, so what is still to come lies upstream, at -x. Bed coordinates are world coordinates
at the first capture: `elapsed_s` after it, every point of the bed is `speed_m_s * elapsed_s` further
along x. Crop rows run along x (seedlings at a spacing, with jitter), weeds of the six classes are
scattered at a density (a Poisson count, uniform positions, between and in the rows), stones and
straw lie on the soil, under one of the four lights.

Rendering cost does not grow with the bed's length: the bed is cut along x into tiles of about the
footprint's length, each with its own vertex and index arrays, and a frame draws only the tiles that
overlap the view at its offset. A tile set's Scene is kept while the view stays on it, so the
renderer (whose upload cache keys on the Scene object) uploads it once.
"""
from __future__ import annotations

from collections import OrderedDict
from dataclasses import dataclass, field, replace

import numpy as np

from weed_sim import geometry as g
from weed_sim.camera import StereoCamera
from weed_sim.ground_truth import frame_truth, FrameTruth
from weed_sim.imaging import develop_pair, Sensor
from weed_sim.laser import draw_beam, LaserUnit
from weed_sim.plants import CLASS_NAMES, CROP_CLASS
from weed_sim.render import StereoRenderer
from weed_sim.scene import (_add_distractors, _soil_look, add_plant, Ground, Lighting, make_ground, make_lighting,
                            pixel_to_ground, PlacedPlant, Scene)

# The field trial's seed S makes its bed from the entropy words (FIELD_TRIAL_TAG, S) and its sensor
# noise from (FIELD_TRIAL_TAG, S, SENSOR_STREAM): the tag as first word keeps them apart from every
# data-set scene (one word, DATASET_SEED_BASE + k) and evaluation scene (EVALUATION_TAG first).
FIELD_TRIAL_TAG = 0x464C44   # 'FLD'
SENSOR_STREAM = 1
GROUND_RESOLUTION = (180, 120)   # make_ground's grid over one footprint, x by y
MIN_BASE_SPACING_M = 0.01        # a weed placed this close to another plant's base would share its stem
ROW_JITTER_M = 0.004             # a seedling's offset across its row (drilling is not exact)
SWITCH_TRIES = 20
CACHED_SCENES = 3


def field_trial_entropy(seed: int, stream: int = 0) -> list[int]:
    """The entropy words of a field trial's `seed`: its bed (stream 0) or its sensor noise (SENSOR_STREAM)."""
    return [FIELD_TRIAL_TAG, int(seed)] + ([int(stream)] if stream else [])


@dataclass(frozen=True)
class BedPlant(PlacedPlant):
    """A plant of the bed; `reference_world` is its base in bed coordinates (world, at the first capture)."""

    radius_m: float = 0.0                 # footprint: largest horizontal distance of its geometry from its base
    appears_after_s: float | None = None  # the switching weed: hidden until this long after the first capture


@dataclass
class BedTile:
    """A stretch of the bed along x: its soil strip, the plants whose bases lie on it, its stones and straw."""

    columns: tuple[int, int]   # the strip's first and last column of the bed's ground grid
    x_min: float               # bed x extent of its geometry (leaves reach past the strip)
    x_max: float
    vertices: np.ndarray
    indices: np.ndarray
    plants: list[BedPlant]
    distractor_instances: list[int]


@dataclass
class BedFrame:
    """One capture of the bed: both developed views and the exact truth, the bed `offset_x` along x."""

    elapsed_s: float
    offset_x: float
    left: np.ndarray    # (H, W, 3) uint8 RGB, rectified
    right: np.ndarray
    truth: FrameTruth
    laser_point_camera: np.ndarray | None = None   # where the beam met the scene, if it was on


@dataclass
class FieldBed:
    camera: StereoCamera
    speed_m_s: float
    duration_s: float
    ground: Ground
    plants: list[BedPlant]     # every plant, indexed by instance
    tiles: list[BedTile]
    lighting: Lighting
    soil_colour: tuple[float, float, float]
    soil: tuple[float, float, float, float]
    texture_seed: tuple[float, float]
    _scenes: OrderedDict = field(default_factory=OrderedDict, repr=False)

    def offset_at(self, elapsed_s: float) -> float:
        return self.speed_m_s * elapsed_s

    def hidden_at(self, elapsed_s: float) -> tuple[int, ...]:
        """Instances not yet on the bed at `elapsed_s` (the switching weed, before its time)."""
        return tuple(p.instance for p in self.plants if p.appears_after_s is not None and elapsed_s < p.appears_after_s)

    def tiles_in_view(self, offset_x: float) -> tuple[int, ...]:
        """The tiles whose geometry overlaps the view's ground footprint when the bed is `offset_x` along."""
        view_x0, view_x1 = self.camera.ground_footprint()[:2]
        return tuple(k for k, tile in enumerate(self.tiles)
                     if tile.x_max >= view_x0 - offset_x and tile.x_min <= view_x1 - offset_x)

    def visible_scene(self, offset_x: float) -> Scene:
        """What the camera can see with the bed `offset_x` along: render it with offset (offset_x, 0, 0)."""
        return self.scene(self.tiles_in_view(offset_x), offset_x)

    def scene(self, tiles: tuple[int, ...], offset_x: float = 0.0) -> Scene:
        """The Scene of these tiles, kept for the next frames on them.

        Its vertices and plants are in bed coordinates (the renderer's offset moves them). Its ground
        and its soil texture's origin are moved to `offset_x`: the renderer's shadow pass covers the
        ground where it is, and the shader textures the soil at world x, y plus `texture_seed`.
        """
        if tiles not in self._scenes:
            parts = [self.tiles[k] for k in tiles]
            first, last = min(t.columns[0] for t in parts), max(t.columns[1] for t in parts)
            xs = np.linspace(self.ground.x0, self.ground.x1, self.ground.heights.shape[1])
            strip = Ground(float(xs[first]), float(xs[last]), self.ground.y0, self.ground.y1,
                           self.ground.heights[:, first:last + 1])
            vertices, indices = _joined([(t.vertices, t.indices) for t in parts])
            scene = Scene(vertices, indices, [p for t in parts for p in t.plants], strip, self.lighting,
                          self.soil_colour, self.soil, self.texture_seed,
                          distractor_instances=[i for t in parts for i in t.distractor_instances])
            self._scenes[tiles] = (scene, strip)
            while len(self._scenes) > CACHED_SCENES:
                self._scenes.popitem(last=False)
        self._scenes.move_to_end(tiles)
        scene, strip = self._scenes[tiles]
        scene.ground = replace(strip, x0=strip.x0 + offset_x, x1=strip.x1 + offset_x)
        scene.texture_seed = (self.texture_seed[0] - offset_x, self.texture_seed[1])
        return scene


def generate_bed(seed: int | list[int], camera: StereoCamera, *, speed_m_s: float = 0.05, duration_s: float = 60.0,
                 weeds_per_m2: float = 20.0, crop_rows: int = 2, row_spacing_m: float = 0.15,
                 crop_spacing_m: float = 0.10, lighting: str = 'overcast',
                 switch_after_s: float | None = None) -> FieldBed:
    """The bed a run of `duration_s` at `speed_m_s` drives over (0 m/s: a static bed, one view).

    `seed` is used as given: an integer or a list of entropy words; the same arguments give the same
    bed. The field trial's seeds are its own: it passes `field_trial_entropy(S)`, so none of its beds
    starts from a data-set or evaluation scene's generator state (scene_seeds).

    Crop rows lie at `row_spacing_m` apart, centred on the view, a seedling about every
    `crop_spacing_m`; weeds of the six classes come at `weeds_per_m2` over the whole bed, a weed
    within MIN_BASE_SPACING_M of another plant's base left out. With `switch_after_s` (Table 12's
    switching), one more weed lies in the upstream half of the view at that time and is hidden
    until then.
    """
    if speed_m_s < 0 or duration_s < 0:
        raise ValueError(f'speed ({speed_m_s} m/s) and duration ({duration_s} s) must not be negative')
    if switch_after_s is not None and not 0 <= switch_after_s <= duration_s:
        raise ValueError(f'switch_after_s={switch_after_s} is outside the run (0 to {duration_s} s)')
    if crop_spacing_m <= 0:
        raise ValueError(f'crop_spacing_m must be positive, got {crop_spacing_m}')
    rng = np.random.default_rng(seed)
    view_x0, x1, y0, y1 = camera.ground_footprint()
    x0 = view_x0 - speed_m_s * duration_s
    views = (x1 - x0) / (x1 - view_x0)   # the bed's length in footprints
    columns = int(round((GROUND_RESOLUTION[0] - 1) * views)) + 1
    ground = make_ground(rng, (x0, x1, y0, y1), (columns, GROUND_RESOLUTION[1]), feature_scale=views)
    plants: list[BedPlant] = []
    meshes: list[tuple[np.ndarray, np.ndarray]] = []

    def crowded(x: float, y: float) -> bool:
        return any(np.hypot(x - p.reference_world[0], y - p.reference_world[1]) < MIN_BASE_SPACING_M for p in plants)

    def plant(class_id: int, x: float, y: float, appears_after_s: float | None = None) -> None:
        builder = g.MeshBuilder()
        base = np.array([x, y, float(ground.height_at(x, y))])
        placed = add_plant(builder, rng, camera, class_id, base, len(plants))
        vertices, indices = builder.arrays()
        radius = float(np.hypot(vertices[:, 0] - x, vertices[:, 1] - y).max())   # columns 0-2: the position
        plants.append(BedPlant(placed.instance, placed.class_id, placed.label, base, radius, appears_after_s))
        meshes.append((vertices, indices))

    width, height = camera.stereo.width, camera.stereo.height
    row_centre = float(pixel_to_ground(camera, width / 2, height / 2)[1])
    for row in range(crop_rows):
        y = row_centre + (row - (crop_rows - 1) / 2) * row_spacing_m
        if not y0 <= y <= y1:
            continue
        x = x0 + rng.uniform(0, crop_spacing_m)
        while x < x1:
            plant(CROP_CLASS, x, y + rng.normal(0, ROW_JITTER_M))
            x += crop_spacing_m * rng.uniform(0.8, 1.2)
    for _ in range(rng.poisson(weeds_per_m2 * (x1 - x0) * (y1 - y0))):
        x, y, class_id = rng.uniform(x0, x1), rng.uniform(y0, y1), int(rng.integers(len(CLASS_NAMES)))
        if not crowded(x, y):
            plant(class_id, x, y)
    if switch_after_s is not None:
        for _ in range(SWITCH_TRIES):   # upstream (left) in the image: it stays in view a while
            point = pixel_to_ground(camera, rng.uniform(0.2, 0.45) * width, rng.uniform(0.25, 0.75) * height)
            x, y = point[0] - speed_m_s * switch_after_s, point[1]
            if not crowded(x, y):
                break
        plant(int(rng.integers(len(CLASS_NAMES))), x, y, appears_after_s=switch_after_s)
    tiles = _cut_tiles(rng, ground, plants, meshes, max(1, int(round(views))))
    soil_colour, soil = _soil_look(rng)
    return FieldBed(camera, speed_m_s, duration_s, ground, plants, tiles, make_lighting(lighting, rng), soil_colour,
                    soil, tuple(rng.uniform(0, 1000, 2)))


def _cut_tiles(rng: np.random.Generator, ground: Ground, plants: list[BedPlant],
               meshes: list[tuple[np.ndarray, np.ndarray]], count: int) -> list[BedTile]:
    """`count` tiles along x: each its strip of soil, its stones and straw, and the plants based on it."""
    columns = ground.heights.shape[1]
    edges = np.linspace(0, columns - 1, count + 1).round().astype(int)
    xs = np.linspace(ground.x0, ground.x1, columns)
    bases = np.array([p.reference_world[0] for p in plants])
    owner = np.clip(np.searchsorted(xs[edges], bases, side='right') - 1, 0, count - 1)
    next_instance = len(plants)
    tiles = []
    for k in range(count):
        first, last = int(edges[k]), int(edges[k + 1])
        builder = g.MeshBuilder()
        ground.add_to(builder, (first, last))
        distractors = _add_distractors(builder, rng, ground, (xs[first], xs[last], ground.y0, ground.y1),
                                       next_instance)
        next_instance += len(distractors)
        members = [i for i in range(len(plants)) if owner[i] == k]
        vertices, indices = _joined([builder.arrays()] + [meshes[i] for i in members])
        tiles.append(BedTile((first, last), float(vertices[:, 0].min()), float(vertices[:, 0].max()), vertices,
                             indices, [plants[i] for i in members], distractors))
    return tiles


def _joined(meshes: list[tuple[np.ndarray, np.ndarray]]) -> tuple[np.ndarray, np.ndarray]:
    """One vertex buffer and index list from several (each part's indices count from its first vertex)."""
    starts = np.cumsum([0] + [len(vertices) for vertices, _ in meshes[:-1]])
    return (np.concatenate([vertices for vertices, _ in meshes]),
            np.concatenate([indices + np.int32(start) for (_, indices), start in zip(meshes, starts)]))


def capture(bed: FieldBed, renderer: StereoRenderer, elapsed_s: float, *, beam: tuple[float, float] | None = None,
            laser: LaserUnit = LaserUnit(), sensor: Sensor = Sensor(),
            rng: np.random.Generator | None = None) -> BedFrame:
    """The bed `elapsed_s` after the first capture, with the spot where a beam at (pan, tilt) meets it."""
    offset_x = bed.offset_at(elapsed_s)
    offset = (offset_x, 0.0, 0.0)
    scene = bed.visible_scene(offset_x)
    hidden = bed.hidden_at(elapsed_s)
    render = renderer.render(scene, camera=bed.camera, offset=offset, hidden=hidden)
    truth = frame_truth(scene, bed.camera, render, offset=offset, hidden=hidden)
    spot = draw_beam(laser, *beam, bed.camera, render) if beam is not None else None
    left, right = develop_pair(render, scene.lighting, sensor, rng)
    return BedFrame(elapsed_s, offset_x, left, right, truth, spot)

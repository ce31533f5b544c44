"""Weed plants of the paper's six classes, and crop seedlings as look-alike distractors.

Each generator adds one plant to a MeshBuilder under an instance id and returns its
reference point: the centre of its base on the ground, where the meristem is and a
laser aims. Sizes scale with a growth stage; colours, counts and angles vary.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

from weed_common.classes import CROP_LABEL
from weed_sim import geometry as g

CLASS_NAMES = ('barnyard_grass', 'crabgrass', 'canada_thistle', 'shepherds_purse', 'carolina_geranium',
               'roundleaf_toothcup')
CROP_CLASS = -1


@dataclass(frozen=True)
class PlantSpec:
    class_id: int
    base: np.ndarray  # world, on the ground
    stage: float      # growth stage, scales sizes (about 0.5 young .. 1.5 mature)
    yaw: float


def _green(rng: np.random.Generator, hue: tuple[float, float, float], spread: float = 0.12) -> np.ndarray:
    colour = np.asarray(hue) * rng.uniform(1 - spread, 1 + spread, 3) * rng.uniform(0.8, 1.2)
    return np.clip(colour, 0.01, 0.95)


def _rosette(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int, *, hue, leaves, pitch,
             length, width, bend, cup: float, shape: int, lobes=(0.0, 0.0), lobe_depth=(0.0, 0.0), tip=(0.0, 0.0),
             lift_step: float = 0.0, yaw_jitter: float = 0.3, segments: tuple[int, int] = (10, 2)) -> None:
    """Leaves (or blades) fanning out of one base at golden-angle steps.

    Ranges are (low, high), drawn once per plant for the outline's lobes and per leaf
    for the rest; `tip` is the outline's last parameter (spines, or a grass's purple base).
    """
    colour = _green(rng, hue)
    lobe_count = rng.uniform(*lobes)
    for k in range(rng.integers(*leaves)):
        g.leaf(b, p.base + [0, 0, 0.001 + lift_step * k], yaw=p.yaw + k * 2.4 + rng.normal(0, yaw_jitter),
               pitch=rng.uniform(*pitch), length=p.stage * rng.uniform(*length), width=p.stage * rng.uniform(*width),
               bend=-rng.uniform(*bend), cup=cup,
               shape=(shape, lobe_count, rng.uniform(*lobe_depth), rng.uniform(*tip)),
               albedo=colour, instance=instance, nu=segments[0], nv=segments[1])


def barnyard_grass(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    """Few coarse, upright, arching blades with a purplish base."""
    _rosette(b, p, rng, instance, hue=(0.16, 0.36, 0.08), leaves=(4, 9), pitch=(0.7, 1.3), length=(0.04, 0.10),
             width=(0.0025, 0.0045), bend=(0.35, 0.8), cup=0.12, shape=g.SHAPE_BLADE, tip=(0.4, 0.9),
             yaw_jitter=0.35, segments=(14, 2))


def crabgrass(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    """Many slender, low, spreading blades, lighter green."""
    _rosette(b, p, rng, instance, hue=(0.30, 0.48, 0.12), leaves=(8, 18), pitch=(0.2, 0.75), length=(0.03, 0.08),
             width=(0.0012, 0.0022), bend=(0.2, 0.6), cup=0.12, shape=g.SHAPE_BLADE, yaw_jitter=0.35,
             segments=(10, 2))


def canada_thistle(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    """A rosette of dark, lanceolate, wavy-lobed leaves with spiny tips and a pale midrib."""
    _rosette(b, p, rng, instance, hue=(0.10, 0.26, 0.08), leaves=(5, 10), pitch=(0.1, 0.45), length=(0.035, 0.075),
             width=(0.008, 0.015), bend=(0.1, 0.35), cup=-0.25, shape=g.SHAPE_SPINY_LOBED, lobes=(3, 6),
             lobe_depth=(0.25, 0.45), tip=(0.6, 0.6), lift_step=0.002, yaw_jitter=0.2, segments=(16, 6))


def shepherds_purse(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    """A flat basal rosette of deeply (runcinately) lobed leaves."""
    _rosette(b, p, rng, instance, hue=(0.20, 0.38, 0.13), leaves=(6, 14), pitch=(0.0, 0.2), length=(0.03, 0.065),
             width=(0.006, 0.012), bend=(0.0, 0.15), cup=0.1, shape=g.SHAPE_RUNCINATE, lobes=(4, 7),
             lobe_depth=(0.55, 0.8), lift_step=0.0008, yaw_jitter=0.15, segments=(16, 6))


def _stem(b: g.MeshBuilder, base: np.ndarray, yaw: float, reach: float, rise: np.ndarray, *, colour,
          instance: int) -> np.ndarray:
    """A stalk from `base` along `yaw`, `reach` metres out, rising by `rise` (one height per sample)."""
    t = np.linspace(0, 1, len(rise))[:, None]
    path = base + np.hstack([np.cos(yaw) * reach * t, np.sin(yaw) * reach * t, rise[:, None]])
    g.ribbon(b, path, 0.0012, albedo=colour, material=g.LEAF, instance=instance)
    return path


def carolina_geranium(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    """Round, palmately divided, toothed leaves held up on long reddish stalks."""
    colour = _green(rng, (0.20, 0.40, 0.14))
    stalk_colour = _green(rng, (0.35, 0.22, 0.14))
    for k in range(rng.integers(3, 7)):
        yaw = p.yaw + k * 2.4 + rng.normal(0, 0.2)
        reach = p.stage * rng.uniform(0.012, 0.035)
        rise = p.stage * rng.uniform(0.015, 0.04) * np.sin(np.linspace(0, 1, 8) * np.pi / 2)
        path = _stem(b, p.base, yaw, reach, rise, colour=stalk_colour, instance=instance)
        diameter = p.stage * rng.uniform(0.02, 0.04)
        # The blade is centred on the stalk's end: start half a diameter behind it.
        centre_offset = np.array([np.cos(yaw), np.sin(yaw), 0.0]) * diameter / 2
        g.leaf(b, path[-1] - centre_offset, yaw=yaw, pitch=rng.uniform(-0.15, 0.2), length=diameter,
               width=diameter / 2, bend=0.05, cup=-0.15, shape=(g.SHAPE_PALMATE, 5, rng.uniform(0.55, 0.75), 0.0),
               albedo=colour, instance=instance, nu=14, nv=14)


def roundleaf_toothcup(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    """Short creeping stems with pairs of small, opposite, round leaves."""
    colour = _green(rng, (0.26, 0.44, 0.16))
    stem_colour = _green(rng, (0.45, 0.25, 0.20))
    for k in range(rng.integers(2, 5)):
        yaw = p.yaw + k * 2.1 + rng.normal(0, 0.3)
        length = p.stage * rng.uniform(0.02, 0.045)
        rise = 0.008 * p.stage * np.sin(np.linspace(0, 1, 10) * 2)
        path = _stem(b, p.base, yaw, length, rise, colour=stem_colour, instance=instance)
        for node in range(int(rng.integers(2, 5))):
            anchor = path[2 + node * 2 if 2 + node * 2 < len(path) else -1]
            size = p.stage * rng.uniform(0.005, 0.009)
            for sign in (-1, 1):  # opposite leaves
                g.leaf(b, anchor + [0, 0, 0.0005], yaw=yaw + sign * np.pi / 2 + rng.normal(0, 0.15),
                       pitch=rng.uniform(0.0, 0.3), length=size, width=size * 0.45, bend=0.0, cup=-0.1,
                       shape=(g.SHAPE_ROUND, 0, 0, 0), albedo=colour, instance=instance, nu=6, nv=6)


def crop_seedling(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    """A dicot crop seedling (two cotyledons and ovate true leaves on an upright stem)."""
    colour = _green(rng, (0.24, 0.46, 0.10))
    height = p.stage * rng.uniform(0.015, 0.035)
    stem = p.base + np.array([[0, 0, 0], [0, 0, height / 2], [0.001, 0, height]])
    g.ribbon(b, stem, 0.0015, albedo=colour * 0.8, material=g.LEAF, instance=instance)
    for k, (length, width) in enumerate([(0.012, 0.004), (0.012, 0.004), (0.03, 0.009), (0.026, 0.008)]):
        g.leaf(b, stem[-1], yaw=p.yaw + k * np.pi / 2 + (0 if k < 2 else 0.6), pitch=rng.uniform(0.1, 0.5),
               length=p.stage * length, width=p.stage * width, bend=-0.2, cup=-0.2,
               shape=(g.SHAPE_ROUND, 0, 0, 0), albedo=colour, instance=instance, nu=8, nv=6)


GENERATORS: dict[int, Callable[..., None]] = {
    0: barnyard_grass, 1: crabgrass, 2: canada_thistle, 3: shepherds_purse, 4: carolina_geranium,
    5: roundleaf_toothcup, CROP_CLASS: crop_seedling,
}


def class_label(class_id: int) -> str:
    return CROP_LABEL if class_id == CROP_CLASS else CLASS_NAMES[class_id]

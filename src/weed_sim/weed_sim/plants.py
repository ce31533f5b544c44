"""Weed plants of the paper's six classes, and crop seedlings as look-alike distractors.

Each generator adds one plant to a MeshBuilder under an instance id and returns its
reference point: the centre of its base on the ground, where the meristem is and a
laser aims. Sizes scale with a growth stage; colours, counts and angles vary.
"""
from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np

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


def _grass_tuft(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int, *, hue, blades, pitch,
                length, width, bend, base_tint, segments: int) -> None:
    """Blades fanning out of one base; the ranges given as (low, high) are drawn per blade."""
    colour = _green(rng, hue)
    for k in range(rng.integers(*blades)):
        g.leaf(b, p.base + [0, 0, 0.001], yaw=p.yaw + k * 2.4 + rng.normal(0, 0.35),
               pitch=rng.uniform(*pitch), length=p.stage * rng.uniform(*length), width=p.stage * rng.uniform(*width),
               bend=-rng.uniform(*bend), cup=0.12, shape=(g.SHAPE_BLADE, 0.0, 0.0, rng.uniform(*base_tint)),
               albedo=colour, instance=instance, nu=segments, nv=2)


def barnyard_grass(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    """Few coarse, upright, arching blades with a purplish base."""
    _grass_tuft(b, p, rng, instance, hue=(0.16, 0.36, 0.08), blades=(4, 9), pitch=(0.7, 1.3), length=(0.04, 0.10),
                width=(0.0025, 0.0045), bend=(0.35, 0.8), base_tint=(0.4, 0.9), segments=14)


def crabgrass(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    """Many slender, low, spreading blades, lighter green."""
    _grass_tuft(b, p, rng, instance, hue=(0.30, 0.48, 0.12), blades=(8, 18), pitch=(0.2, 0.75), length=(0.03, 0.08),
                width=(0.0012, 0.0022), bend=(0.2, 0.6), base_tint=(0.0, 0.0), segments=10)


def canada_thistle(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    colour = _green(rng, (0.10, 0.26, 0.08))
    lobes = rng.uniform(3, 6)
    for k in range(rng.integers(5, 10)):
        g.leaf(b, p.base + [0, 0, 0.002 + 0.002 * k], yaw=p.yaw + k * 2.4 + rng.normal(0, 0.2),
               pitch=rng.uniform(0.1, 0.45), length=p.stage * rng.uniform(0.035, 0.075),
               width=p.stage * rng.uniform(0.008, 0.015), bend=-rng.uniform(0.1, 0.35), cup=-0.25,
               shape=(g.SHAPE_SPINY_LOBED, lobes, rng.uniform(0.25, 0.45), 0.6), albedo=colour,
               instance=instance, nu=16, nv=6)


def shepherds_purse(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    colour = _green(rng, (0.20, 0.38, 0.13))
    lobes = rng.uniform(4, 7)
    for k in range(rng.integers(6, 14)):
        g.leaf(b, p.base + [0, 0, 0.001 + 0.0008 * k], yaw=p.yaw + k * 2.4 + rng.normal(0, 0.15),
               pitch=rng.uniform(0.0, 0.2), length=p.stage * rng.uniform(0.03, 0.065),
               width=p.stage * rng.uniform(0.006, 0.012), bend=-rng.uniform(0.0, 0.15), cup=0.1,
               shape=(g.SHAPE_RUNCINATE, lobes, rng.uniform(0.55, 0.8), 0.0), albedo=colour, instance=instance,
               nu=16, nv=6)


def carolina_geranium(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    colour = _green(rng, (0.20, 0.40, 0.14))
    stalk_colour = _green(rng, (0.35, 0.22, 0.14))
    for k in range(rng.integers(3, 7)):
        yaw = p.yaw + k * 2.4 + rng.normal(0, 0.2)
        reach = p.stage * rng.uniform(0.012, 0.035)
        rise = p.stage * rng.uniform(0.015, 0.04)
        t = np.linspace(0, 1, 8)[:, None]
        path = p.base + np.hstack([np.cos(yaw) * reach * t, np.sin(yaw) * reach * t, rise * np.sin(t * np.pi / 2)])
        g.ribbon(b, path, 0.0012, albedo=stalk_colour, material=g.LEAF, instance=instance)
        diameter = p.stage * rng.uniform(0.02, 0.04)
        # The blade is centred on the stalk's end: start half a diameter behind it.
        centre_offset = np.array([np.cos(yaw), np.sin(yaw), 0.0]) * diameter / 2
        g.leaf(b, path[-1] - centre_offset, yaw=yaw, pitch=rng.uniform(-0.15, 0.2), length=diameter,
               width=diameter / 2, bend=0.05, cup=-0.15, shape=(g.SHAPE_PALMATE, 5, rng.uniform(0.55, 0.75), 0.0),
               albedo=colour, instance=instance, nu=14, nv=14)


def roundleaf_toothcup(b: g.MeshBuilder, p: PlantSpec, rng: np.random.Generator, instance: int) -> None:
    colour = _green(rng, (0.26, 0.44, 0.16))
    stem_colour = _green(rng, (0.45, 0.25, 0.20))
    for k in range(rng.integers(2, 5)):
        yaw = p.yaw + k * 2.1 + rng.normal(0, 0.3)
        length = p.stage * rng.uniform(0.02, 0.045)
        t = np.linspace(0, 1, 10)[:, None]
        path = p.base + np.hstack([np.cos(yaw) * length * t, np.sin(yaw) * length * t, 0.008 * p.stage * np.sin(t * 2)])
        g.ribbon(b, path, 0.0012, albedo=stem_colour, material=g.LEAF, instance=instance)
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
    return 'crop' if class_id == CROP_CLASS else CLASS_NAMES[class_id]

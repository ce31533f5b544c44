"""Which seed makes which scene: the data sets' scenes and the evaluations' never meet.

- `sim yolo` / `sim stereo` scene k: the integer seed DATASET_SEED_BASE + k (one 32-bit word
  of entropy for numpy's SeedSequence); `dataset_seeds(n)` names a set's seeds, which the data
  set's data.yaml and the weights trained on it record.
- an evaluation tool's scene k of its `--seed S` at height h: the entropy words
  (EVALUATION_TAG, S, k, h in mm). SeedSequence hashes every word of its entropy, so a
  four-word entropy gives another generator state than any one-word seed: whatever S, no
  evaluation scene is a training scene.
- `sim stereo --mix` things scene k (weed_sim.things): the entropy words (THINGS_TAG, k).
- `sim bags --large` sequence with scene seed b: b itself (the committed bags), or with `--seed S`
  the entropy words (LARGE_BAGS_TAG, S, b): other scenes for each S, none a training scene.
"""
from __future__ import annotations

import numpy as np

from weed_sim.camera import StereoCamera
from weed_sim.scene import LIGHTING_NAMES, SCENE_KINDS
from weed_sim.sequences import SequenceSpec, static_sequence

DATASET_SEED_BASE = 10_000
EVALUATION_TAG = 0x41494D   # 'AIM'
LARGE_BAGS_TAG = 0x424147   # 'BAG'
THINGS_TAG = 0x544847       # 'THG'


def dataset_seeds(scenes: int, first_scene: int = 0) -> list[int]:
    """The first and last scene seed of a data set of `scenes` scenes from scene index `first_scene`."""
    return [DATASET_SEED_BASE + first_scene, DATASET_SEED_BASE + first_scene + scenes - 1]


def large_bag_seed(base: int, seed: int | None) -> int | list[int]:
    """The scene seed of the `sim bags --large` sequence whose committed seed is `base`, drawn from `seed`."""
    return base if seed is None else [LARGE_BAGS_TAG, int(seed), base]


def things_scene_seed(index: int) -> list[int]:
    """The seed of things scene `index` of a stereo set (`sim stereo --mix`)."""
    return [THINGS_TAG, int(index)]


def dataset_scene(index: int, camera: StereoCamera) -> SequenceSpec:
    """Scene `index` of a data set: heights, tilts, kinds and lightings cycle through their ranges."""
    seed = DATASET_SEED_BASE + index
    rng = np.random.default_rng(seed)
    at = camera.at(float(rng.uniform(0.25, 1.0)), float(rng.uniform(0.0, 0.25)))
    return static_sequence(seed, at, at.height_m, frames=1, kind=SCENE_KINDS[index % len(SCENE_KINDS)],
                           lighting=LIGHTING_NAMES[(index // len(SCENE_KINDS)) % len(LIGHTING_NAMES)])


def evaluation_scene(seed: int, index: int, camera: StereoCamera, height_m: float, *, frames: int = 1,
                     lighting: str | None = None) -> SequenceSpec:
    """Scene `index` of an evaluation run with `seed`, the camera straight down at `height_m`.

    Layouts cycle through mixed, many and border scenes; lightings through the four conditions
    unless `lighting` names one.
    """
    entropy = [EVALUATION_TAG, int(seed), int(index), int(round(height_m * 1000))]
    kinds = ('mixed', 'many', 'border')
    light = lighting or LIGHTING_NAMES[(index // len(kinds)) % len(LIGHTING_NAMES)]
    return static_sequence(entropy, camera, height_m, frames=frames, kind=kinds[index % len(kinds)], lighting=light)

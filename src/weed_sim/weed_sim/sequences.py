"""Frame sequences the paper's experiments need, each a list of rendered frames.

- static: one scene, the camera at a set height, fresh sensor noise per frame (Table 9);
- board: a flat board with target dots at known coordinates (Table 11);
- conveyor: plants on a belt crossing the view at a set speed, with target switching
  (one plant removed, another placed) (Table 12);
- any of them with a laser spot from commanded angles drawn in (closed-loop pointing).
"""
from __future__ import annotations

from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from weed_sim.camera import StereoCamera
from weed_sim.ground_truth import frame_truth, FrameTruth
from weed_sim.imaging import develop_pair, Sensor
from weed_sim.laser import draw_beam, LaserUnit
from weed_sim.render import StereoRenderer
from weed_sim.scene import generate_board, generate_scene, Scene

FRAME_PERIOD_NS = 100_000_000  # 10 Hz
START_NS = 1_765_000_000 * 1_000_000_000  # fixed epoch: sequences are deterministic


@dataclass
class Frame:
    index: int
    stamp_ns: int
    left: np.ndarray   # (H, W, 3) uint8 RGB, rectified
    right: np.ndarray
    truth: FrameTruth
    laser_point_camera: np.ndarray | None = None  # where the beam met the scene, if it was on


# Commanded angles (pan, tilt) for a frame, from the truth of the frame before; None = laser off.
LaserCommand = Callable[[int, FrameTruth | None], tuple[float, float] | None]


@dataclass
class SequenceSpec:
    scene: Scene
    camera: StereoCamera
    frames: int
    velocity: tuple[float, float, float] = (0.0, 0.0, 0.0)  # belt velocity, m/s in the world frame
    switches: tuple[tuple[int, int, int], ...] = ()         # (frame, instance removed, instance placed)
    seed: int | list[int] = 0   # a numpy seed: an integer or a list of entropy words


def render_sequence(spec: SequenceSpec, *, sensor: Sensor = Sensor(), renderer: StereoRenderer | None = None,
                    laser: LaserUnit | None = None, command: LaserCommand | None = None) -> Iterator[Frame]:
    renderer = renderer or StereoRenderer(spec.camera)
    rng = np.random.default_rng(spec.seed)
    hidden = {placed for _, _, placed in spec.switches}
    truth: FrameTruth | None = None
    for index in range(spec.frames):
        for frame_at, removed, placed in spec.switches:
            if index == frame_at:
                hidden.discard(placed)
                hidden.add(removed)
        offset = np.asarray(spec.velocity) * index * FRAME_PERIOD_NS / 1e9
        render = renderer.render(spec.scene, camera=spec.camera, offset=offset, hidden=sorted(hidden))
        current = frame_truth(spec.scene, spec.camera, render, offset=offset, hidden=hidden)
        spot = None
        if laser is not None and command is not None:
            angles = command(index, truth)
            if angles is not None:
                spot = draw_beam(laser, *angles, spec.camera, render)
        left, right = develop_pair(render, spec.scene.lighting, sensor, rng)
        truth = current
        yield Frame(index, START_NS + index * FRAME_PERIOD_NS, left, right, current, spot)


def static_sequence(seed: int | list[int], camera: StereoCamera, height_m: float, *, frames: int = 10,
                    kind: str = 'mixed', lighting: str = 'overcast') -> SequenceSpec:
    at = camera.at(height_m)
    return SequenceSpec(generate_scene(seed, at, kind=kind, lighting=lighting), at, frames, seed=seed)


def board_sequence(seed: int | list[int], camera: StereoCamera, height_m: float = 0.3, *, frames: int = 10,
                   lighting: str = 'overcast') -> SequenceSpec:
    at = camera.at(height_m)
    return SequenceSpec(generate_board(seed, at, lighting=lighting), at, frames, seed=seed)


def conveyor_sequence(seed: int | list[int], camera: StereoCamera, *, speed: float = 0.05, frames: int = 30,
                      lighting: str = 'overcast', switch_frame: int | None = None) -> SequenceSpec:
    """Plants on a belt moving along +x at `speed` m/s; the belt is as long as the run needs."""
    travel = speed * frames * FRAME_PERIOD_NS / 1e9
    scene = generate_scene(seed, camera, kind='mixed', lighting=lighting, extent_x=travel)
    switches = ()
    if switch_frame is not None and len(scene.plants) >= 2:
        removed, placed = scene.plants[0].instance, scene.plants[1].instance
        switches = ((switch_frame, removed, placed),)
    return SequenceSpec(scene, camera, frames, velocity=(speed, 0.0, 0.0), switches=switches, seed=seed)

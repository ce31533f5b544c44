"""Image formation: exposure, white balance, blur, sensor noise, gamma, 8-bit output.

Both sensors of the stereo pair share exposure and white balance (the OAK-D-SR syncs
them); each gets its own noise, as two real sensors do.
"""
from __future__ import annotations

from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
import functools

import cv2
import numpy as np

from weed_sim.render import StereoRender
from weed_sim.scene import Lighting

LUMA = np.array([0.2126, 0.7152, 0.0722], np.float32)


@dataclass(frozen=True)
class Sensor:
    """OV9782-like: a small global-shutter pixel, so shot noise matters in dim light."""

    full_well: float = 5000.0   # electrons at the brightest 8-bit value
    read_noise: float = 5.0     # electrons (rms)
    blur_sigma: float = 0.7     # pixels: lens and mild defocus
    target_mean: float = 0.18   # auto exposure: mean linear luminance it aims for
    max_gain: float = 60.0      # exposure and analog gain limit (night frames stay dark and noisy)
    gamma: float = 2.2
    noise: bool = True


def exposure_and_balance(radiance: np.ndarray, lighting: Lighting, sensor: Sensor) -> tuple[float, np.ndarray]:
    """Auto exposure gain and white balance gains, from the left view."""
    # White balance for the illuminant (a preset, as field robots fix it) with a small error.
    balance = lighting.illuminant[1] / lighting.illuminant * np.asarray(lighting.white_balance_error)
    means = radiance.reshape(-1, 3).mean(0) * balance + 1e-6
    gain = min(sensor.target_mean / float(means @ LUMA), sensor.max_gain)
    return gain, balance.astype(np.float32)


def develop(radiance: np.ndarray, gain: float, balance: np.ndarray, sensor: Sensor,
            rng: np.random.Generator | None) -> np.ndarray:
    """Linear radiance to an 8-bit RGB image, as the sensor and its ISP would."""
    image = radiance * (gain * balance)
    if sensor.blur_sigma > 0:
        image = cv2.GaussianBlur(image, (0, 0), sensor.blur_sigma)
    electrons = np.clip(image, 0.0, 1.0) * sensor.full_well
    if sensor.noise and rng is not None:
        sigma = np.sqrt(electrons + sensor.read_noise ** 2)
        electrons = electrons + sigma * rng.standard_normal(electrons.shape, dtype=np.float32)
    # 12-bit linear codes through a gamma look-up table, as the ISP does (and fast).
    codes = np.clip(electrons * (4095.0 / sensor.full_well), 0, 4095).astype(np.uint16)
    return _gamma_table(sensor.gamma)[codes]


@functools.cache
def _gamma_table(gamma: float) -> np.ndarray:
    return (np.linspace(0.0, 1.0, 4096) ** (1.0 / gamma) * 255.0 + 0.5).astype(np.uint8)


_DEVELOPERS = ThreadPoolExecutor(max_workers=2, thread_name_prefix='develop')


def develop_pair(render: StereoRender, lighting: Lighting, sensor: Sensor,
                 rng: np.random.Generator | None) -> tuple[np.ndarray, np.ndarray]:
    """Both views at once (numpy and OpenCV release the GIL), each with its own noise stream."""
    gain, balance = exposure_and_balance(render.left.radiance, lighting, sensor)
    streams = rng.spawn(2) if rng is not None else (None, None)
    jobs = [_DEVELOPERS.submit(develop, view.radiance, gain, balance, sensor, stream)
            for view, stream in zip((render.left, render.right), streams)]
    return jobs[0].result(), jobs[1].result()

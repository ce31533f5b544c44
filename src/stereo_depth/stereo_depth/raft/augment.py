"""Training augmentation for stereo pairs, after the official RAFT-Stereo augmentor (dense ground truth).

Every transform keeps the pair rectified and the ground truth consistent: a spatial scale
resizes both views and the disparity together and multiplies the disparity by the x-scale;
photometric changes never move a pixel. Images are HxWx3 uint8 RGB, disparity HxW float32
px (left view, NaN = unknown). Randomness comes only from the numpy Generator passed in.
"""
from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

# RGB -> YIQ; a hue shift is a rotation of the (I, Q) chroma plane.
_YIQ = np.array([[0.299, 0.587, 0.114], [0.596, -0.274, -0.322], [0.211, -0.523, 0.312]], np.float32)
_RGB = np.linalg.inv(_YIQ).astype(np.float32)
_GREY = np.array([0.299, 0.587, 0.114], np.float32)


@dataclass(frozen=True)
class Jitter:
    """Colour-jitter ranges as torchvision's ColorJitter: factors drawn from [1 - x, 1 + x]; hue in turns."""

    brightness: float = 0.4
    contrast: float = 0.4
    saturation: tuple[float, float] = (0.6, 1.4)
    hue: float = 0.5 / 3.14  # official: up to about +-0.16 of a turn

    def sample(self, rng: np.random.Generator) -> tuple[float, float, float, float, np.ndarray]:
        """Factors (brightness, contrast, saturation, hue) and the order they are applied in."""
        return (rng.uniform(1 - self.brightness, 1 + self.brightness),
                rng.uniform(1 - self.contrast, 1 + self.contrast),
                rng.uniform(*self.saturation), rng.uniform(-self.hue, self.hue), rng.permutation(4))

    @staticmethod
    def apply(image: np.ndarray, factors: tuple[float, float, float, float, np.ndarray]) -> np.ndarray:
        """uint8 RGB image with the sampled factors applied (in their order), clipped to 0..255."""
        brightness, contrast, saturation, hue, order = factors
        x = image.astype(np.float32)
        for step in order:
            if step == 0:
                x = x * brightness
            elif step == 1:
                mean = float((x @ _GREY).mean())
                x = (x - mean) * contrast + mean
            elif step == 2:
                grey = (x @ _GREY)[..., None]
                x = (x - grey) * saturation + grey
            else:
                angle = 2 * np.pi * hue
                rotation = np.array([[1, 0, 0], [0, np.cos(angle), -np.sin(angle)],
                                     [0, np.sin(angle), np.cos(angle)]], np.float32)
                x = x @ (_RGB @ rotation @ _YIQ).T
            x = np.clip(x, 0, 255)
        return x.astype(np.uint8)


@dataclass(frozen=True)
class StereoAugmentor:
    """Random crop of `crop` (H, W) with the official augmentations.

    spatial_scale: log2 range of the zoom (official --spatial_scale; (0, 0) = none), with an
        x/y stretch of up to 2**+-max_stretch with probability stretch_prob; the zoom is raised where
        needed so the crop fits.
    asymmetric_prob: chance that each view gets its own colour jitter (else one for both).
    eraser_prob: chance of 1-2 rectangles of mean colour pasted into the right view (occlusions).
    """

    crop: tuple[int, int]
    spatial_scale: tuple[float, float] = (0.0, 0.0)
    stretch_prob: float = 0.8
    max_stretch: float = 0.2
    jitter: Jitter = Jitter()
    asymmetric_prob: float = 0.2
    eraser_prob: float = 0.5

    def __call__(self, left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
                 rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        left, right, disparity = self._scale(left, right, disparity, rng)
        left, right, disparity = self._crop(left, right, disparity, rng)
        left, right = self._colour(left, right, rng)
        return left, self._erase(right, rng), disparity

    def _scale(self, left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
               rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        height, width = disparity.shape
        fit = max((self.crop[0] + 8) / height, (self.crop[1] + 8) / width)
        low, high = self.spatial_scale
        scale = 2 ** rng.uniform(low, high) if high > low else 2 ** low
        scale_x = scale_y = scale
        if high > low and rng.random() < self.stretch_prob:
            scale_x *= 2 ** rng.uniform(-self.max_stretch, self.max_stretch)
            scale_y *= 2 ** rng.uniform(-self.max_stretch, self.max_stretch)
        scale_x, scale_y = max(scale_x, fit), max(scale_y, fit)
        if scale_x == 1.0 and scale_y == 1.0:
            return left, right, disparity
        size = (int(round(width * scale_x)), int(round(height * scale_y)))
        resize = [cv2.resize(image, size, interpolation=cv2.INTER_LINEAR) for image in (left, right)]
        # Nearest for the truth: interpolating would blend known depths with unknown ones and across edges.
        truth = cv2.resize(disparity, size, interpolation=cv2.INTER_NEAREST) * np.float32(scale_x)
        return resize[0], resize[1], truth

    def _crop(self, left: np.ndarray, right: np.ndarray, disparity: np.ndarray,
              rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        crop_h, crop_w = self.crop
        height, width = disparity.shape
        if height < crop_h or width < crop_w:
            raise ValueError(f'crop {crop_h}x{crop_w} (HxW) does not fit a {height}x{width} frame; '
                             f'give a smaller --image_size or a larger --spatial_scale')
        y, x = int(rng.integers(0, height - crop_h + 1)), int(rng.integers(0, width - crop_w + 1))
        window = (slice(y, y + crop_h), slice(x, x + crop_w))
        return left[window], right[window], disparity[window]

    def _colour(self, left: np.ndarray, right: np.ndarray, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        if rng.random() < self.asymmetric_prob:
            return self.jitter.apply(left, self.jitter.sample(rng)), self.jitter.apply(right, self.jitter.sample(rng))
        factors = self.jitter.sample(rng)
        return self.jitter.apply(left, factors), self.jitter.apply(right, factors)

    def _erase(self, right: np.ndarray, rng: np.random.Generator) -> np.ndarray:
        if rng.random() >= self.eraser_prob:
            return right
        right = right.copy()
        mean = right.reshape(-1, 3).mean(axis=0)
        height, width = right.shape[:2]
        for _ in range(int(rng.integers(1, 3))):
            x, y = int(rng.integers(0, width)), int(rng.integers(0, height))
            dx, dy = (int(v) for v in rng.integers(50, 100, size=2))
            right[y:y + dy, x:x + dx] = mean
        return right

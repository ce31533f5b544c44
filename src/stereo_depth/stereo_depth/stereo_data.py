"""Stereo pairs with ground-truth disparity, as one iterator type for evaluation.

Every reader yields `StereoSample`s: a rectified pair (HxWx3 RGB or HxW grey uint8),
the left-view ground truth (HxW float32 px, `x_right = x_left - d`, NaN = unknown) and
an optional evaluation mask (HxW bool, True = evaluate; non-occluded where the data
set publishes it). Sources:

- the simulator's stereo export: `ROOT/{split}/{name}_left.png`, `{name}_right.png`,
  `{name}_disparity.npy` (float32 px, 0 = unknown), see weed_sim.export;
- Middlebury 2003 Cones (quarter size) in shared data `stereo-gt/cones`;
- Middlebury 2006 Aloe (full size) in shared data `stereo-gt/aloe`;
- Middlebury 2014 Motorcycle (quarter size) bundled with scikit-image, when installed.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

NAMED_SETS = ('cones', 'aloe', 'motorcycle')


@dataclass(frozen=True)
class StereoSample:
    name: str
    left: np.ndarray
    right: np.ndarray
    disparity: np.ndarray  # float32 px, NaN = unknown
    mask: np.ndarray | None = None  # bool, True = evaluate
    max_disparity: float | None = None  # the search range the data set publishes (px), if any

    def search_range(self, multiple: int = 16) -> int:
        """A disparity search width covering the scene: published range or GT maximum, rounded up."""
        top = self.max_disparity if self.max_disparity is not None else float(np.nanmax(self.disparity)) + 1
        return int(np.ceil(top / multiple) * multiple)


def read_image(path: Path) -> np.ndarray:
    """A PNG/JPEG as RGB (HxWx3) or grey (HxW) uint8; ValueError when unreadable."""
    image = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if image is None:
        raise ValueError(f'cannot read image {path}')
    if image.dtype != np.uint8:
        raise ValueError(f'{path}: expected an 8-bit image, got {image.dtype}')
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB)
    return image


def _unknown_to_nan(disparity: np.ndarray, unknown: float) -> np.ndarray:
    disparity = disparity.astype(np.float32, copy=True)
    disparity[(disparity == unknown) | ~np.isfinite(disparity)] = np.nan
    return disparity


def simulator(root: Path, split: str = 'val') -> Iterator[StereoSample]:
    """The simulator's stereo export under `root/split`, sorted by frame name."""
    folder = Path(root) / split
    lefts = sorted(folder.glob('*_left.png'))
    if not lefts:
        raise ValueError(f'no *_left.png in {folder} (a weed_sim stereo export has ROOT/{{train,val}}/)')
    for left_path in lefts:
        name = left_path.name[:-len('_left.png')]
        truth = np.load(folder / f'{name}_disparity.npy')
        yield StereoSample(name, read_image(left_path), read_image(folder / f'{name}_right.png'),
                           _unknown_to_nan(truth, 0.0))


def cones(shared_data: Path) -> Iterator[StereoSample]:
    """Middlebury 2003 Cones, quarter size, grey, with its non-occluded mask."""
    folder = Path(shared_data) / 'stereo-gt' / 'cones'
    mask = read_image(folder / 'mask_nonocc.png') == 255
    yield StereoSample('cones', read_image(folder / 'left.png'), read_image(folder / 'right.png'),
                       _unknown_to_nan(np.load(folder / 'disp_gt.npy'), np.inf), mask, max_disparity=64)


def aloe(shared_data: Path) -> Iterator[StereoSample]:
    """Middlebury 2006 Aloe, full size, colour; uint8 ground truth, 0 = unknown (no occlusion mask)."""
    folder = Path(shared_data) / 'stereo-gt' / 'aloe'
    yield StereoSample('aloe', read_image(folder / 'aloeL.jpg'), read_image(folder / 'aloeR.jpg'),
                       _unknown_to_nan(read_image(folder / 'aloeGT.png'), 0.0))


def motorcycle() -> Iterator[StereoSample]:
    """Middlebury 2014 Motorcycle, quarter size, from scikit-image (no network needed)."""
    from skimage.data import stereo_motorcycle  # imported here: only this set needs scikit-image

    left, right, truth = stereo_motorcycle()
    yield StereoSample('motorcycle', np.ascontiguousarray(left), np.ascontiguousarray(right),
                       _unknown_to_nan(truth, np.inf))


def open_dataset(spec: str, shared_data: Path | None = None, split: str = 'val') -> Iterator[StereoSample]:
    """Samples of a named set (cones, aloe, motorcycle) or of a simulator export folder."""
    if spec in ('cones', 'aloe'):
        if shared_data is None or not (Path(shared_data) / 'stereo-gt' / spec).is_dir():
            raise ValueError(f"'{spec}' lives in the shared data's stereo-gt/{spec}; "
                             f'not found under {shared_data} (set WEEDBOT_SHARED_DATA)')
        return cones(shared_data) if spec == 'cones' else aloe(shared_data)
    if spec == 'motorcycle':
        return motorcycle()
    if not Path(spec).is_dir():
        raise ValueError(f"'{spec}' is neither one of {list(NAMED_SETS)} nor a folder")
    return simulator(Path(spec), split)

"""Stereo pairs with ground-truth disparity, as one iterator type for evaluation.

Every reader yields `StereoSample`s: a rectified pair (HxWx3 RGB or HxW grey uint8),
the left-view ground truth (HxW float32 px, `x_right = x_left - d`, NaN = unknown) and
an optional evaluation mask (HxW bool, True = evaluate; non-occluded where the data
set publishes it). Sources:

- the simulator's stereo export: `ROOT/{split}/{name}_left.png`, `{name}_right.png`,
  `{name}_disparity.npy` (float32 px, 0 = unknown), see weed_sim.export;
- Middlebury 2003 Cones (quarter size) in shared data `stereo-gt/cones`;
- Middlebury 2006 Aloe (full size) in shared data `stereo-gt/aloe`;
- Middlebury 2014 Motorcycle (quarter size) bundled with scikit-image, when installed;
- any scene folder in the Middlebury 2014 layout (`im0.png`, `im1.png`, `disp0GT.pfm`, optional
  `mask0nocc.png` and `calib.txt`), on its own or under the shared data's `stereo-gt/`.

`real` is every real scene at hand: each folder of `stereo-gt/` and Motorcycle.
"""
from __future__ import annotations

from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

NAMED_SETS = ('cones', 'aloe', 'motorcycle', 'real')
MIDDLEBURY_2014_FILES = ('im0.png', 'im1.png', 'disp0GT.pfm')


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


def read_pfm(path: Path) -> np.ndarray:
    """A one-channel PFM image (Middlebury's ground truth) as HxW float32, top row first."""
    with open(path, 'rb') as stream:
        if stream.readline().strip() != b'Pf':
            raise ValueError(f'{path}: not a one-channel PFM file (header Pf)')
        width, height = (int(v) for v in stream.readline().split())
        scale = float(stream.readline())
        data = np.frombuffer(stream.read(), '<f4' if scale < 0 else '>f4')
    if data.size != width * height:
        raise ValueError(f'{path}: {data.size} values for {width}x{height}')
    return np.flipud(data.reshape(height, width)).astype(np.float32)  # PFM stores the bottom row first


def middlebury_2014(folder: Path) -> Iterator[StereoSample]:
    """One scene in the Middlebury 2014 layout; inf = unknown, `mask0nocc.png` 255 = non-occluded, `calib.txt` ndisp."""
    folder = Path(folder)
    missing = [name for name in MIDDLEBURY_2014_FILES if not (folder / name).is_file()]
    if missing:
        raise ValueError(f'{folder}: no {", ".join(missing)} '
                         f'(a Middlebury 2014 scene has {", ".join(MIDDLEBURY_2014_FILES)})')
    mask_path = folder / 'mask0nocc.png'
    mask = read_image(mask_path) == 255 if mask_path.is_file() else None
    calib = {}
    if (folder / 'calib.txt').is_file():
        calib = dict(line.split('=', 1) for line in (folder / 'calib.txt').read_text().split() if '=' in line)
    yield StereoSample(folder.name, read_image(folder / 'im0.png'), read_image(folder / 'im1.png'),
                       _unknown_to_nan(read_pfm(folder / 'disp0GT.pfm'), np.inf), mask,
                       max_disparity=float(calib['ndisp']) if 'ndisp' in calib else None)


def real_scenes(shared_data: Path | None) -> Iterator[StereoSample]:
    """Every real scene: each folder of the shared data's stereo-gt/ (cones, aloe, Middlebury 2014), then Motorcycle."""
    folder = None if shared_data is None else Path(shared_data) / 'stereo-gt'
    for scene in sorted(p for p in folder.iterdir() if p.is_dir()) if folder is not None and folder.is_dir() else []:
        if scene.name == 'cones':
            yield from cones(shared_data)
        elif scene.name == 'aloe':
            yield from aloe(shared_data)
        else:
            yield from middlebury_2014(scene)
    yield from motorcycle()


def open_dataset(spec: str, shared_data: Path | None = None, split: str = 'val') -> Iterator[StereoSample]:
    """Samples of a named set (cones, aloe, motorcycle, real), a Middlebury 2014 scene folder or a simulator export."""
    if spec in ('cones', 'aloe'):
        if shared_data is None or not (Path(shared_data) / 'stereo-gt' / spec).is_dir():
            raise ValueError(f"'{spec}' lives in the shared data's stereo-gt/{spec}; "
                             f'not found under {shared_data} (set WEEDBOT_SHARED_DATA)')
        return cones(shared_data) if spec == 'cones' else aloe(shared_data)
    if spec == 'motorcycle':
        return motorcycle()
    if spec == 'real':
        return real_scenes(shared_data)
    if not Path(spec).is_dir():
        raise ValueError(f"'{spec}' is neither one of {list(NAMED_SETS)} nor a folder")
    if (Path(spec) / 'im0.png').is_file():
        return middlebury_2014(Path(spec))
    return simulator(Path(spec), split)

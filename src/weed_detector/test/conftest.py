"""Fixtures the detector tests share."""
from __future__ import annotations

import cv2
import numpy as np
import pytest


@pytest.fixture(scope='session')
def tiny_set(tmp_path_factory):
    """Six 128x128 images with a red (class 0) and a blue (class 1) rectangle; val = train."""
    root = tmp_path_factory.mktemp('tiny')
    (root / 'images' / 'train').mkdir(parents=True)
    (root / 'labels' / 'train').mkdir(parents=True)
    rng = np.random.default_rng(0)
    for i in range(6):
        image = np.full((128, 128, 3), 90, np.uint8)
        rows = []
        for class_id, colour in ((0, (0, 0, 255)), (1, (255, 0, 0))):
            w, h = (int(v) for v in rng.integers(20, 45, 2))
            x, y = int(rng.integers(0, 128 - w)), int(rng.integers(0, 128 - h))
            cv2.rectangle(image, (x, y), (x + w - 1, y + h - 1), colour, -1)
            rows.append(f'{class_id} {(x + w / 2) / 128} {(y + h / 2) / 128} {w / 128} {h / 128}')
        cv2.imwrite(str(root / 'images' / 'train' / f'{i}.png'), image)
        (root / 'labels' / 'train' / f'{i}.txt').write_text('\n'.join(rows) + '\n')
    (root / 'data.yaml').write_text('path: .\ntrain: images/train\nval: images/train\nnames: [red, blue]\n')
    return root / 'data.yaml'

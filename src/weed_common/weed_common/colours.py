"""One colour per class, shared by every picture and marker so a class looks the same everywhere."""
from __future__ import annotations

# Matplotlib's tab10: distinct on soil and leaves, and for the common colour-vision deficiencies.
_TAB10 = ((31, 119, 180), (255, 127, 14), (44, 160, 44), (214, 39, 40), (148, 103, 189),
          (140, 86, 75), (227, 119, 194), (127, 127, 127), (188, 189, 34), (23, 190, 207))


def class_colour(class_id: int) -> tuple[int, int, int]:
    """(r, g, b) 0..255 for a class id; ids beyond ten repeat the palette."""
    return _TAB10[int(class_id) % len(_TAB10)]

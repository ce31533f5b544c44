"""The annotated picture of a frame: what the graph found in it and what the laser does about it.

ROS-free: it reads the fields of a weed_msgs/WeedTargetArray and a weed_msgs/LaserState (or any
objects with the same fields) and draws onto a numpy RGB image. The weeds report writes these pictures
to PNG files and the live view publishes them on `view/annotated`; both draw through `annotate`.

Drawn: each weed target's box and label (track id, class, score; depth and laser-frame position) in
its class colour, a red cross at its aim point (the plant's base, projected with the camera's P);
each crop's box in white with its no-fire zone (its footprint radius, projected at its depth) and the
words "crop: no fire"; a ring on the target the laser is aimed at; and a banner with the laser's
state: firing at which target, or why it does not fire.
"""
from __future__ import annotations

from collections import OrderedDict

import cv2
import numpy as np

from weed_common.cdr import header_stamp_ns
from weed_common.colours import class_colour

LIFECYCLE_ACTIVE = 3   # lifecycle_msgs/State PRIMARY_STATE_ACTIVE
LIFECYCLE_NAMES = {1: 'unconfigured', 2: 'inactive', 3: 'active', 4: 'finalized'}
RED = (255, 0, 0)
WHITE = (255, 255, 255)
BLACK = (0, 0, 0)
FIRING_COLOUR = (255, 64, 0)
HOLDING_COLOUR = (255, 200, 0)
CIRCLE_POINTS = 48   # corners of the polygon a no-fire circle is drawn as


def laser_status(state) -> tuple[str, bool]:
    """(a line saying what the laser does and, when it does not fire, why; whether it is firing)."""
    if state is None:
        return 'laser: no state received (is the laser driver running?)', False
    if state.fault_code:
        return f'laser: not firing: fault {state.fault_code}: {state.fault_text or "no text"}', False
    if state.lifecycle_state != LIFECYCLE_ACTIVE:
        name = LIFECYCLE_NAMES.get(state.lifecycle_state, str(state.lifecycle_state))
        return f'laser: not firing: driver {name} (activate it to shoot)', False
    if not state.armed:
        return 'laser: not firing: not armed', False
    if state.firing:
        return f'laser: FIRING at #{state.target_id}' if state.has_target else 'laser: FIRING', True
    if state.has_target:
        return f'laser: aimed at #{state.target_id}, not firing (moving there, or held: stale, near a crop)', False
    return 'laser: armed, no target', False


def project(projection: np.ndarray, point) -> tuple[float, float] | None:
    """Pixel (edge coordinates, as the boxes) of a camera-frame point, or None behind the camera."""
    u, v, w = projection @ np.array([point.x, point.y, point.z, 1.0])
    if w <= 0:
        return None
    # P maps to pixel-centre coordinates: pixel centre u is edge coordinate u + 0.5.
    return u / w + 0.5, v / w + 0.5


def _text(canvas: np.ndarray, text: str, origin: tuple[int, int], colour, scale: float) -> None:
    for ink, width in ((BLACK, 3), (colour, 1)):   # a dark outline keeps it legible on leaves
        cv2.putText(canvas, text, origin, cv2.FONT_HERSHEY_SIMPLEX, 0.5 * scale, ink, width, cv2.LINE_AA)


def _scaled_box(t, zoom: float) -> tuple[int, int, int, int]:
    return tuple(int(round(v * zoom)) for v in (t.x_min, t.y_min, t.x_max, t.y_max))


def annotate(rgb: np.ndarray, targets, projection: np.ndarray | None, laser=None, zoom: float = 1.0) -> np.ndarray:
    """An RGB copy of the image, resized by `zoom`, with the targets, crops and laser state drawn in.

    `targets` is a WeedTargetArray, `projection` the left camera's 3x4 P (None: no aim crosses or
    no-fire circles), `laser` the newest LaserState (None: none received).
    """
    canvas = np.ascontiguousarray(rgb)
    interpolation = cv2.INTER_AREA if zoom < 1 else cv2.INTER_LINEAR
    canvas = cv2.resize(canvas, None, fx=zoom, fy=zoom, interpolation=interpolation) if zoom != 1 else canvas.copy()
    scale = max(0.8, canvas.shape[1] / 1600)
    status, firing = laser_status(laser)
    aimed = laser.target_id if laser is not None and laser.has_target else None
    for t in targets.targets:
        colour = class_colour(t.class_id)
        x0, y0, x1, y1 = _scaled_box(t, zoom)
        cv2.rectangle(canvas, (x0, y0), (x1 - 1, y1 - 1), colour, 2)
        p = t.position_laser
        lines = [f'#{t.track_id} {t.label} {t.score:.2f}', f'z {t.depth * 1000:.0f} mm',
                 f'({p.x * 1000:.0f}, {p.y * 1000:.0f}, {p.z * 1000:.0f}) mm']
        for k, text in enumerate(lines):
            _text(canvas, text, (x0, max(y0 - 6 - int((len(lines) - 1 - k) * 22 * scale), 12)), colour, scale)
        centre = project(projection, t.position_camera) if projection is not None else None
        if centre is not None:
            centre = (int(round(centre[0] * zoom)), int(round(centre[1] * zoom)))
            cv2.drawMarker(canvas, centre, RED, cv2.MARKER_CROSS, int(16 * scale) + 4, 2)
            if t.track_id == aimed:
                cv2.circle(canvas, centre, int(14 * scale) + 4, FIRING_COLOUR if firing else HOLDING_COLOUR, 2)
    for t in targets.crops:
        x0, y0, x1, y1 = _scaled_box(t, zoom)
        cv2.rectangle(canvas, (x0, y0), (x1 - 1, y1 - 1), WHITE, 2)
        _text(canvas, f'crop: no fire {t.score:.2f}', (x0, max(y0 - 6, 12)), WHITE, scale)
        zone = _no_fire_zone(projection, t, zoom) if projection is not None else None
        if zone is not None:
            cv2.polylines(canvas, [zone], True, WHITE, 1, cv2.LINE_AA)
    banner_height = int(26 * scale)
    canvas[:banner_height] //= 3   # darkened, so the line reads on any image
    _text(canvas, status, (6, int(18 * scale)), FIRING_COLOUR if firing else WHITE, scale)
    return canvas


def _no_fire_zone(projection: np.ndarray, crop, zoom: float) -> np.ndarray | None:
    """The crop's footprint (radius around its position, across the optical axis) as an image polygon."""
    c = crop.position_camera
    if c.z <= 0 or crop.radius <= 0:
        return None
    angles = np.linspace(0.0, 2 * np.pi, CIRCLE_POINTS, endpoint=False)
    points = np.stack([c.x + crop.radius * np.cos(angles), c.y + crop.radius * np.sin(angles),
                       np.full_like(angles, c.z), np.ones_like(angles)])
    u, v, w = projection @ points
    return np.round(np.stack([(u / w + 0.5) * zoom, (v / w + 0.5) * zoom], axis=1)).astype(np.int32)


class ImagesByStamp:
    """The newest serialized left images by capture stamp, waiting for the targets of their frame.

    The targets come some stages after their image; the bytes stay as they arrived (decoded only when
    a frame is drawn). `add` raises weed_common.cdr.CdrError for bytes that are not an Image.
    """

    def __init__(self, kept: int) -> None:
        self._kept = kept
        self._images: OrderedDict[int, bytes] = OrderedDict()

    def add(self, data: bytes) -> None:
        self._images[header_stamp_ns(data)] = data
        while len(self._images) > self._kept:
            self._images.popitem(last=False)

    def get(self, stamp_ns: int) -> bytes | None:
        return self._images.get(stamp_ns)

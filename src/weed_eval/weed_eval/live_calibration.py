"""`laser-calibrate --live`: the spots of the running laser unit, seen by the running camera, over ROS.

For each commanded angle: AIM through the driver's `~/calibration_beam` (beam off), take the first
stereo pair stamped `frame_margin_s` after the beam went off (the laser-off frame), wait for the
axes to settle, PULSE the beam, and take a pair stamped inside the span the driver vouches the beam
was on (`frame_margin_s` in from either end; left and right matched by stamp). The driver is put in
its calibrating mode for the run (no target is shot meanwhile) and back after it, however it ends.

`FramePairs` (ROS-free) keeps the newest stereo pairs by stamp; `CalibrationClient` is the rclpy side.
"""
from __future__ import annotations

from collections import OrderedDict
from collections.abc import Callable, Sequence
from dataclasses import dataclass
import sys
import threading
import time

import numpy as np
from tqdm import tqdm

from laser_driver.calibration import SpotObservation
from weed_common.stereo import RectifiedStereo
from weed_eval.laser_calibration import Acceptance, CalibrationFailed, observe, SpotTally

PAIRS_KEPT = 30              # stereo pairs buffered: a few seconds of camera at any usual rate
SETTLE_MARGIN_S = 0.05       # waited beyond the device's own settle estimate
MOVING_RETRIES = 10          # a pulse refused because the axes still move is asked again this often
PERIOD_SPARE = 1.25          # a pulse spans this many camera periods (with the margins): stamps jitter
RATE_PAIRS = 4               # stereo pairs that tell the camera's rate before the first aim
PULSE_TRIES = 3              # pulses per angle before a missing lit frame counts against the angle


@dataclass(frozen=True)
class LiveSettings:
    driver: str = '/laser_driver'
    pulse_s: float = 0.0          # 0: the shortest that surely holds a camera frame
    frame_margin_s: float = 0.04
    timeout_s: float = 10.0
    passes: int = 1


class FramePairs:
    """The newest left/right images by capture stamp; a pair is complete once both views of a stamp are in."""

    def __init__(self, kept: int = PAIRS_KEPT) -> None:
        self._kept = kept
        self._views: OrderedDict[int, dict[str, np.ndarray]] = OrderedDict()
        self._newest_ns = 0
        self._changed = threading.Condition()

    def add(self, side: str, stamp_ns: int, pixels: np.ndarray) -> None:
        with self._changed:
            self._views.setdefault(stamp_ns, {})[side] = pixels
            self._views.move_to_end(stamp_ns)
            while len(self._views) > self._kept:
                self._views.popitem(last=False)
            self._newest_ns = max(self._newest_ns, stamp_ns)
            self._changed.notify_all()

    def stamps(self) -> list[int]:
        """The stamps of the complete pairs, oldest first."""
        with self._changed:
            return sorted(stamp for stamp, views in self._views.items() if len(views) == 2)

    def wait_pair(self, start_ns: int, end_ns: int | None, timeout_s: float) -> tuple[np.ndarray, np.ndarray] | None:
        """The first complete pair stamped in [start_ns, end_ns] (None: no end); None once none can come.

        None can come once a frame stamped after `end_ns` is in (frames arrive in stamp order), or
        after `timeout_s`.
        """
        deadline = time.monotonic() + timeout_s
        with self._changed:
            while True:
                for stamp in sorted(self._views):
                    views = self._views[stamp]
                    if stamp >= start_ns and (end_ns is None or stamp <= end_ns) and len(views) == 2:
                        return views['left'], views['right']
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (end_ns is not None and self._newest_ns > end_ns):
                    return None
                self._changed.wait(min(remaining, 0.05))


class CalibrationClient:
    """An rclpy node of its own: the camera's topics in, the driver's calibration services out."""

    def __init__(self, settings: LiveSettings) -> None:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
        from sensor_msgs.msg import CameraInfo, Image
        from std_srvs.srv import SetBool

        from weed_common.images import to_rgb
        from weed_common.qos import publisher_qos, sensor_qos
        from weed_common.sync import stamp_ns
        from weed_msgs.srv import CalibrationBeam

        self.settings = settings
        self.frames = FramePairs()
        self.infos: dict[str, object] = {}
        self._beam_type = CalibrationBeam
        self._context = rclpy.Context()
        rclpy.init(context=self._context)
        self.node = rclpy.create_node('laser_calibrate', context=self._context)
        for side in ('left', 'right'):
            def on_image(msg: Image, side=side) -> None:
                self.frames.add(side, stamp_ns(msg.header), np.array(to_rgb(msg)))

            def on_info(msg: CameraInfo, side=side) -> None:
                self.infos[side] = msg
            self.node.create_subscription(Image, f'stereo/{side}/image_rect', on_image, sensor_qos(depth=4))
            self.node.create_subscription(CameraInfo, f'stereo/{side}/camera_info', on_info, publisher_qos())
        driver = settings.driver.rstrip('/')
        self._mode = self.node.create_client(SetBool, f'{driver}/calibrating')
        self._beam = self.node.create_client(CalibrationBeam, f'{driver}/calibration_beam')
        self._executor = SingleThreadedExecutor(context=self._context)
        self._executor.add_node(self.node)
        self._spinner = threading.Thread(target=self._executor.spin, daemon=True)
        self._spinner.start()

    def close(self) -> None:
        self._executor.shutdown()
        self.node.destroy_node()
        self._context.try_shutdown()
        self._spinner.join(timeout=5.0)

    def now_ns(self) -> int:
        return self.node.get_clock().now().nanoseconds

    def _call(self, client, request):
        if not client.wait_for_service(timeout_sec=self.settings.timeout_s):
            raise CalibrationFailed(f'no service {client.srv_name}: is the laser driver ({self.settings.driver}) '
                                    'running?')
        done = threading.Event()
        future = client.call_async(request)
        future.add_done_callback(lambda _: done.set())
        if not done.wait(self.settings.timeout_s):
            raise CalibrationFailed(f'{client.srv_name} did not answer within {self.settings.timeout_s:g} s')
        return future.result()

    def calibrating(self, on: bool) -> None:
        from std_srvs.srv import SetBool

        response = self._call(self._mode, SetBool.Request(data=on))
        if not response.success:
            raise CalibrationFailed(f'the laser driver: {response.message}')

    def leave_calibration(self) -> None:
        """Beam off and the driver back to shooting, however the run ended; a failure here is printed, not raised.

        Raising would hide why the run ended; the driver's own rules keep a unit left in calibrating mode safe.
        """
        try:
            self.beam('OFF')
            self.calibrating(False)
        except CalibrationFailed as exc:
            print(f'laser-calibrate: could not take the driver out of its calibrating mode: {exc}', file=sys.stderr)

    def beam(self, command: str, **fields):
        """One ~/calibration_beam request (AIM, PULSE or OFF); the response, refused or not."""
        request = self._beam_type.Request(command=getattr(self._beam_type.Request, command), **fields)
        return self._call(self._beam, request)

    def stereo(self) -> RectifiedStereo:
        """The rectified pair from the camera_info topics, once both have come."""
        deadline = time.monotonic() + self.settings.timeout_s
        while len(self.infos) < 2:
            if time.monotonic() > deadline:
                missing = ', '.join(f'stereo/{side}/camera_info' for side in ('left', 'right')
                                    if side not in self.infos)
                raise CalibrationFailed(f'no camera_info on {missing} within {self.settings.timeout_s:g} s: is the '
                                        'camera running?')
            time.sleep(0.05)
        try:
            return RectifiedStereo.from_camera_info(self.infos['left'], self.infos['right'])
        except ValueError as exc:
            raise CalibrationFailed(f'unusable camera_info: {exc}') from None


def _ns(stamp) -> int:
    return stamp.sec * 1_000_000_000 + stamp.nanosec


def pulse_for(stamps: Sequence[int], settings: LiveSettings) -> float:
    """The pulse (s): `settings.pulse_s`, or (0) the shortest that surely holds a frame at the camera's rate.

    CalibrationFailed when the camera sends too few pairs to tell, or a given pulse is too short for it.
    """
    if len(stamps) < RATE_PAIRS:
        raise CalibrationFailed(f'fewer than {RATE_PAIRS} stereo pairs (left and right with one stamp) in '
                                f'{settings.timeout_s:g} s: is the camera publishing stereo/left|right/image_rect?')
    # The usual period: a frame the camera drops now and then costs a second pulse, not the run.
    period_s = float(np.median(np.diff(stamps))) / 1e9
    shortest_s = PERIOD_SPARE * period_s + 2 * settings.frame_margin_s
    if not settings.pulse_s:
        return round(shortest_s, 3)
    window_s = settings.pulse_s - 2 * settings.frame_margin_s
    if window_s < period_s:
        raise CalibrationFailed(f'a pulse of {settings.pulse_s:g} s leaves {window_s:.3f} s for a frame inside it'
                                f' (--frame_margin_s {settings.frame_margin_s:g} at each end), '
                                f"less than the camera's frame period of {period_s:.3f} s: raise --pulse_s (up to the "
                                "driver's calibration_pulse_max_s), leave it 0 (the shortest that works), or raise the "
                                'camera rate')
    return settings.pulse_s


def _aim(client: CalibrationClient, pan: float, tilt: float) -> tuple[int, float]:
    """AIM; when the beam was surely off (ns) and when the axes will have settled (time.monotonic)."""
    response = client.beam('AIM', pan=pan, tilt=tilt)
    if not response.success:
        raise CalibrationFailed(f'the laser driver refused to aim at ({pan:.4f}, {tilt:.4f}) rad: {response.message}')
    return _ns(response.beam_from), time.monotonic() + response.settle_s + SETTLE_MARGIN_S


def _lit_pair(client: CalibrationClient, settled: float, pulse_s: float) -> tuple[np.ndarray, np.ndarray] | None:
    """PULSE where the axes are and a pair from inside it; None when no frame fell inside PULSE_TRIES pulses."""
    s = client.settings
    margin_ns = round(s.frame_margin_s * 1e9)
    time.sleep(max(settled - time.monotonic(), 0.0))
    for _ in range(PULSE_TRIES):
        for _ in range(MOVING_RETRIES):
            response = client.beam('PULSE', duration_s=pulse_s)
            if response.success or 'moving' not in response.message:
                break
            time.sleep(SETTLE_MARGIN_S)
        if not response.success:
            raise CalibrationFailed(f'the laser driver refused the pulse: {response.message}')
        lit = client.frames.wait_pair(_ns(response.beam_from) + margin_ns, _ns(response.beam_until) - margin_ns,
                                      pulse_s + s.timeout_s)
        if lit is not None:
            return lit
        # The pulse ends on its own; the next starts once it has.
        time.sleep(max((_ns(response.beam_until) - client.now_ns()) / 1e9, 0.0) + SETTLE_MARGIN_S)
    return None


def ask(text: str) -> None:
    """The prompt between passes: its own line (a program driving the tool reads lines), then Enter."""
    print(text, flush=True)
    input()


def live_observations(angles: Sequence[tuple[float, float]], settings: LiveSettings, tally: SpotTally,
                      acceptance: Acceptance, prompt: Callable[[str], None] = ask) -> list[SpotObservation]:
    """Every pass over `angles` on the running graph; `prompt` asks for the camera or board to move between passes."""
    client = CalibrationClient(settings)
    observations: list[SpotObservation] = []
    try:
        stereo = client.stereo()
        deadline = time.monotonic() + settings.timeout_s
        while len(client.frames.stamps()) < RATE_PAIRS and time.monotonic() < deadline:
            time.sleep(0.05)
        pulse_s = pulse_for(client.frames.stamps(), settings)
        client.calibrating(True)
        try:
            for number in range(1, settings.passes + 1):
                if number > 1:
                    prompt(f'pass {number} of {settings.passes}: move the camera (or a board under it) to another '
                           'height, keep it still, then press Enter')
                margin_ns = round(settings.frame_margin_s * 1e9)
                for pan, tilt in tqdm(angles, desc=f'pass {number}/{settings.passes}', unit='angle'):
                    tally.aimed += 1
                    off_ns, settled = _aim(client, pan, tilt)
                    dark = client.frames.wait_pair(off_ns + margin_ns, None, settings.timeout_s)
                    lit = _lit_pair(client, settled, pulse_s) if dark is not None else None
                    if lit is None:
                        tally.no_frame += 1
                        continue
                    found = observe(pan, tilt, lit, dark, stereo, tally, acceptance)
                    if found is not None:
                        observations.append(found)
        finally:
            client.leave_calibration()
    finally:
        client.close()
    return observations

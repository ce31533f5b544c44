"""`laser-verify`: closed-loop pointing verification on the simulator (the paper's Table 12).

    ./ws run weed_eval laser-verify --trials 30 --output runs/pointing

Per trial the simulator renders the stereo pair; the perception stages run in this process as
the nodes run them (shipped detector, SGBM, adaptive WLS, localizer with tracking); the driver's
logic picks the target (the highest score not yet shot), predicts it (or not) to the middle of
the shot, and commands the device simulator over a real pseudo-terminal (aim, wait until the axes
settle, fire). Measured:
- response: from the capture of the frame to the laser coming on = this CPU's processing time
  (measured) + the device's time to slew, settle and fire (measured on the simulator);
- error: where the beam at the commanded angles meets the target's ground plane, against the
  target's true base centre at the middle of the shot (where a moving target has got to by
  then); a hit is within 20 mm, as the paper.
Conditions: `static` (one frame, camera 300 mm above the ground), `switching` (a target is
removed and a new one placed: the response runs from the frame where it appears), `conveyor`
(plants on a belt at 50 mm/s; three frames so the tracker has a velocity; with and without
prediction). The hand-eye transform is the simulated unit's true one (calibration error is
measured on its own by laser-calibrate). Prints the table beside the paper's, writes trials.json, table12.md and pointing_errors.png.
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np
from tqdm import tqdm

from laser_driver.device import LaserDevice
from laser_driver.geometry import OutOfReach, PanTiltGeometry
from laser_driver.simulator import DeviceSimulator
from laser_driver.targeting import predict, shot_middle_ns

HIT_RADIUS_M = 0.02
REACH_RAD = 0.9                # the simulated unit's pan and tilt limits: the whole 300 mm view
DWELL_S = 0.2
POLL_S = 0.005                 # the loop's status poll while the axes settle
CONVEYOR_FRAMES = 5            # frames the tracker sees before the shot: its velocity settles over them
CONDITIONS = ('static', 'switching', 'conveyor')
PAPER = {'static': None, 'switching': (96.7, 6.8, 11.5, 185), 'conveyor': (93.3, 9.4, 16.8, 236)}


@dataclass
class Trial:
    condition: str
    predict: bool
    seed: int
    error_m: float
    processing_s: float
    device_s: float

    @property
    def response_s(self) -> float:
        return self.processing_s + self.device_s


class Perception:
    """The detector, disparity, WLS and localizer stages in one process, as the nodes chain them."""

    def __init__(self, hand_eye) -> None:
        from weed_eval.accuracy import shipped_detector
        from localizer.localize import Localizer

        self.detector = shipped_detector()
        self.localizer = Localizer(hand_eye)
        self.estimator = None

    def reset(self) -> None:
        self.localizer.tracker.tracks.clear()

    def __call__(self, frame, camera):
        from weed_eval.accuracy import sgbm_for
        from localizer.localize import Detection
        from wls_refiner import refine

        if self.estimator is None:
            self.estimator = sgbm_for(camera)
        found = np.asarray(self.detector(frame.left)).reshape(-1, 6)
        detections = [Detection(int(c), '', float(s), (x0, y0, x1, y1)) for x0, y0, x1, y1, s, c in found.tolist()]
        initial = self.estimator(frame.left, frame.right)
        refined = refine(initial, frame.left, np.array([d.box for d in detections]).reshape(-1, 4),
                         np.array([d.score for d in detections]))
        return self.localizer.process(frame.stamp_ns, refined, camera, detections, frame.left).targets


class ClosedLoop:
    def __init__(self, scale: float) -> None:
        from localizer.geometry import RectifiedCamera
        from localizer.hand_eye import HandEye
        from weed_sim.camera import StereoCamera
        from weed_sim.laser import LaserUnit

        self.sim_camera = StereoCamera().scaled(scale)
        c = self.sim_camera
        self.camera = RectifiedCamera(c.width, c.height_px, c.fx, c.fy, c.cx, c.cy, c.baseline)
        self.unit = LaserUnit()
        matrix = np.eye(4)
        matrix[:3, :3] = self.unit.rotation_camera.T
        matrix[:3, 3] = -self.unit.rotation_camera.T @ self.unit.position_camera
        self.hand_eye = HandEye(matrix)
        self.geometry = PanTiltGeometry(pan_limits=(-REACH_RAD, REACH_RAD), tilt_limits=(-REACH_RAD, REACH_RAD))
        self.perception = Perception(self.hand_eye)
        self.simulator = DeviceSimulator(heartbeat_timeout_s=2.0, max_on_time_s=1.0, pan_limits=(-REACH_RAD, REACH_RAD),
                                         tilt_limits=(-REACH_RAD, REACH_RAD)).start()
        self.device = LaserDevice(self.simulator.port)
        self.device.open()
        self.info = self.device.handshake()

    def close(self) -> None:
        self.device.stop()
        self.device.close()
        self.simulator.stop()

    def shoot(self, angles: tuple[float, float]) -> float:
        """Arm, then aim, wait until the axes settle, fire: seconds from the aim command to laser on."""
        # Armed per shot: rendering and perception between shots leave the link silent for longer
        # than the device's watchdog allows, which disarms it (as it should).
        self.device.arm()
        started = time.monotonic()
        self.device.aim(*angles)
        while self.device.status().moving:
            time.sleep(POLL_S)
        self.device.fire(DWELL_S)
        on = [event.stamp for event in self.simulator.laser_log if event.on][-1]
        while self.device.status().firing:   # let the shot end before the next trial
            time.sleep(POLL_S)
        return on - started

    def trial(self, condition: str, seed: int, use_prediction: bool) -> Trial | None:
        frames, velocity = self._frames(condition, seed)
        self.perception.reset()
        shot: set[int] = set()
        targets, processing_s = [], 0.0
        for index, frame in enumerate(frames):
            started = time.perf_counter()
            targets = self.perception(frame, self.camera)
            processing_s = time.perf_counter() - started
            if condition == 'switching' and index == 0:
                shot = {t.track_id for t in targets}   # the first frame's weeds are done: only the new one is left
        candidates = [t for t in targets if t.track_id not in shot and self._reachable(t)
                      and (condition != 'conveyor' or np.any(t.velocity_laser))]
        if not candidates:
            return None
        target = max(candidates, key=lambda t: t.detection.score)
        pointing = (self.device.status().pan, self.device.status().tilt)
        capture_ns = frames[-1].stamp_ns
        now_ns = capture_ns + int(processing_s * 1e9)
        angles = self.geometry.angles_for(target.position_laser)
        if use_prediction:
            middle = shot_middle_ns(now_ns, pointing, angles, self.info.slew_rate_rad_s, POLL_S, DWELL_S)
            try:
                angles = self.geometry.angles_for(predict(target.position_laser, target.velocity_laser, capture_ns,
                                                          middle))
            except OutOfReach:   # it will have left the unit's reach: as the driver would, do not shoot
                return None
        device_s = self.shoot(angles)
        elapsed_s = processing_s + device_s + DWELL_S / 2   # capture to the middle of the shot
        return Trial(condition, use_prediction, seed, self._error(frames[-1], target, angles, velocity, elapsed_s),
                     processing_s, device_s)

    def _reachable(self, target) -> bool:
        try:
            self.geometry.angles_for(target.position_laser)
        except OutOfReach:
            return False
        return True

    def _frames(self, condition: str, seed: int):
        from weed_sim.sequences import SequenceSpec, conveyor_sequence, render_sequence, static_sequence

        if condition == 'conveyor':
            spec = conveyor_sequence(seed, self.sim_camera, speed=0.05, frames=CONVEYOR_FRAMES)
        else:
            spec = static_sequence(seed, self.sim_camera, 0.30, frames=2 if condition == 'switching' else 1)
            weeds = [p.instance for p in spec.scene.plants if p.is_weed]
            if condition == 'switching':
                spec = SequenceSpec(spec.scene, spec.camera, 2, switches=((1, weeds[0], weeds[-1]),), seed=seed)
        return list(render_sequence(spec)), np.asarray(spec.velocity, dtype=np.float64)

    def _error(self, frame, target, angles, belt_velocity_world: np.ndarray, elapsed_s: float) -> float:
        """Distance on the target's ground plane from the beam to the true base centre, at the middle of the shot."""
        camera = self.sim_camera
        bases = [p.reference_camera for p in frame.truth.plants if p.is_weed]
        base = min(bases, key=lambda b: np.linalg.norm(b - target.position_camera))
        base = base + camera.rotation_world_from_camera().T @ belt_velocity_world * elapsed_s
        up = camera.rotation_world_from_camera().T @ np.array([0.0, 0.0, 1.0])
        origin = self.unit.position_camera
        direction = self.unit.beam_direction_camera(*angles)
        hit = origin + ((base - origin) @ up) / (direction @ up) * direction
        return float(np.linalg.norm(hit - base))


def summary(trials: list[Trial]) -> list[dict]:
    rows = []
    for condition in CONDITIONS:
        for use_prediction in (False, True):
            chosen = [t for t in trials if t.condition == condition and t.predict == use_prediction]
            if not chosen:
                continue
            errors = np.array([t.error_m for t in chosen]) * 1000
            rows.append({'condition': condition, 'prediction': use_prediction, 'trials': len(chosen),
                         'success_%': float(np.mean(errors <= HIT_RADIUS_M * 1000) * 100),
                         'mean_error_mm': float(errors.mean()), 'max_error_mm': float(errors.max()),
                         'mean_response_ms': float(np.mean([t.response_s for t in chosen]) * 1000),
                         'processing_ms': float(np.mean([t.processing_s for t in chosen]) * 1000),
                         'device_ms': float(np.mean([t.device_s for t in chosen]) * 1000)})
    return rows


def format_table(rows: list[dict]) -> str:
    lines = ['| condition | prediction | trials | success % | mean error mm | max error mm | response ms '
             '(processing + device) | paper |',
             '| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |']
    for r in rows:
        paper = PAPER[r['condition']]
        paper_text = f'{paper[0]} %, {paper[1]} / {paper[2]} mm, {paper[3]} ms' if paper else ''
        lines.append(f"| {r['condition']} | {'yes' if r['prediction'] else 'no'} | {r['trials']} | {r['success_%']:.1f} | "
                     f"{r['mean_error_mm']:.1f} | {r['max_error_mm']:.1f} | {r['mean_response_ms']:.0f} "
                     f"({r['processing_ms']:.0f} + {r['device_ms']:.0f}) | {paper_text} |")
    return '\n'.join(lines)


def table_markdown(rows: list[dict], scale: float) -> str:
    """Table 12 as a markdown fragment, with what it was measured on."""
    return '\n'.join([
        '### Table 12: dynamic pointing (closed loop on the simulator)', '',
        f'Rendered scenes at {scale:g} x 1280x800; perception as the nodes run it on this CPU, the laser unit '
        'simulated behind a real pseudo-terminal; a hit is within 20 mm of the true base centre at the middle '
        "of the shot, as the paper's criterion. Response = this CPU's processing + the simulated unit's slew, "
        "settle and fire. The paper's figures (real unit, real plants) are in the last column.", '',
        format_table(rows), '', '![pointing errors](pointing_errors.png)', '',
    ])


def plot_errors(trials: list[Trial], path: Path) -> None:
    """Each trial's pointing error per condition, with the 20 mm hit radius."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    groups = [(f"{c}{' + prediction' if p and c == 'conveyor' else ''}",
               [t.error_m * 1000 for t in trials if t.condition == c and t.predict == p])
              for c in CONDITIONS for p in (False, True)]
    groups = [(name, errors) for name, errors in groups if errors]
    figure, axes = plt.subplots(figsize=(7, 4))
    for k, (name, errors) in enumerate(groups):
        jitter = np.random.default_rng(k).uniform(-0.15, 0.15, len(errors))
        axes.scatter(np.full(len(errors), k) + jitter, errors, s=14, alpha=0.7)
    axes.axhline(HIT_RADIUS_M * 1000, color='red', linestyle='--', label='hit radius (20 mm)')
    axes.set_xticks(range(len(groups)), [name for name, _ in groups])
    axes.set_ylabel('pointing error (mm)')
    axes.set_title('Pointing error per trial (simulated unit)')
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def run(trials: int, scale: float, conditions=CONDITIONS, first_seed: int = 2000) -> list[Trial]:
    loop = ClosedLoop(scale)
    results: list[Trial] = []
    try:
        loop.trial('static', first_seed - 1, True)   # warm-up: compiles the WLS solver, warms torch

        plan = [(c, p) for c in conditions for p in ((False, True) if c == 'conveyor' else (True,))]
        with tqdm(total=trials * len(plan), desc='trials', unit='trial') as progress:
            for condition, use_prediction in plan:
                seed = first_seed
                done = 0
                while done < trials:
                    trial = loop.trial(condition, seed, use_prediction)
                    seed += 1
                    if trial is not None:   # a scene where nothing new was found counts as no trial
                        results.append(trial)
                        done += 1
                        progress.update()
    finally:
        loop.close()
    return results


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='laser-verify', description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--trials', type=int, default=30, help='trials per condition (and per prediction setting)')
    p.add_argument('--scale', type=float, default=0.5, help='camera resolution factor (1 = 1280x800)')
    p.add_argument('--conditions', nargs='+', choices=CONDITIONS, default=list(CONDITIONS))
    p.add_argument('--output', type=Path, default=Path('runs/pointing'))
    args = p.parse_args(argv)
    trials = run(args.trials, args.scale, args.conditions)
    rows = summary(trials)
    print('\n' + format_table(rows))
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / 'trials.json').write_text(json.dumps(
        {'summary': rows, 'trials': [{**asdict(t), 'response_s': t.response_s} for t in trials],
         'options': {k: str(v) for k, v in vars(args).items()}}, indent=2))
    (args.output / 'table12.md').write_text(table_markdown(rows, args.scale))
    plot_errors(trials, args.output / 'pointing_errors.png')
    print(f"\nwrote {args.output / 'trials.json'}, {args.output / 'table12.md'} and {args.output / 'pointing_errors.png'}")
    return 0


def entry_point() -> None:
    sys.exit(main())

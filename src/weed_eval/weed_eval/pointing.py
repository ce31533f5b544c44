"""`laser-verify`: closed-loop pointing verification on the simulator (the paper's Table 12).

    ./ws run weed_eval laser-verify --trials 30 --output runs/pointing

Per trial the simulator renders the stereo pair; the perception stages run in this process as
the nodes run them (shipped detector, SGBM, adaptive WLS, localizer with tracking); their targets
go to the laser driver's own `ShotController`, stepped every POLL_S as the node's heartbeat steps
it, and its decisions are carried out on the device simulator over a real pseudo-terminal: the
controller chooses the target (under the driver's `policy`, its default unless `--policy`), predicts
it (or not) to the middle of the shot, and decides when to aim, when the axes have settled and when
to fire. Measured:
- response: from the capture of the frame to the laser coming on = this CPU's processing time
  (measured) + the driver's time to aim, let the axes slew and settle, and fire (measured with the
  simulated unit);
- error: where the beam at the commanded angles meets the target's ground plane, against the
  target's true base centre at the middle of the shot (where a moving target has got to by
  then); a hit is within 20 mm, as the paper.
Conditions: `static` (one frame, camera 300 mm above the ground), `switching` (a target is
removed and a new one placed: the response runs from the frame where it appears), `conveyor`
(plants on a belt at 50 mm/s; five frames so the tracker has a velocity, and only tracks with one
are handed to the controller; with and without prediction). The hand-eye transform is the
simulated unit's true one (calibration error is measured on its own by laser-calibrate). Prints
the table beside the paper's, writes trials.json, table12.md and pointing_errors.png.
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, replace
import json
from pathlib import Path
import sys
import time

import numpy as np
from tqdm import tqdm

from laser_driver.controller import (Aim, ControllerSettings, DEFAULTS, Fire, MakeSafe, ShotController, Target,
                                     TargetFrame)
from laser_driver.device import LaserDevice
from laser_driver.geometry import PanTiltGeometry
from laser_driver.simulator import DeviceSimulator
from laser_driver.targeting import POLICIES

HIT_RADIUS_M = 0.02
REACH_RAD = 0.9                # the simulated unit's pan and tilt limits: the whole 300 mm view
POLL_S = 0.005                 # the loop's control period: status poll, then one controller step
# A trial hands the controller one frame's targets and perceives no further frame while it shoots (on
# the robot newer frames keep the data fresh), so the data must not go stale within a trial.
STALE_AFTER_S = 10.0
# Perception runs in this process between the loop's polls and leaves the link quiet meanwhile; the
# device's watchdog, which would disarm it, is not what this measures.
WATCHDOG_S = 30.0
CONVEYOR_FRAMES = 5            # frames the tracker sees before the shot: its velocity settles over them
CONDITIONS = ('static', 'switching', 'conveyor')
PAPER = {'static': None, 'switching': (96.7, 6.8, 11.5, 185), 'conveyor': (93.3, 9.4, 16.8, 236)}


@dataclass
class Trial:
    condition: str
    predict: bool
    seed: int
    error_m: float
    processing_s: float   # capture to the targets handed to the controller
    device_s: float       # then to the laser coming on

    @property
    def response_s(self) -> float:
        return self.processing_s + self.device_s


class Perception:
    """The detector, disparity, WLS and localizer stages as the nodes chain them; the localizer tracks across frames."""

    def __init__(self, hand_eye, detector=None) -> None:
        """detector: a perception.LoadedDetector; the shipped one if None."""
        from localizer.localize import Localizer
        from weed_eval.perception import load_detector

        self.detector = detector or load_detector()
        self.localizer = Localizer(hand_eye)
        self.estimator = None

    def reset(self) -> None:
        self.localizer.tracker.tracks.clear()
        self.localizer.crop_tracker.tracks.clear()

    def __call__(self, frame, camera):
        """The localizer's result (weed targets and crops) for one rendered frame."""
        from weed_eval.perception import refined, sgbm_for

        if self.estimator is None:
            self.estimator = sgbm_for(camera)
        detections = self.detector.detections(frame.left)
        disparity = refined(self.estimator(frame.left, frame.right), frame.left, detections)
        return self.localizer.process(frame.stamp_ns, disparity, camera, detections, frame.left)


class ClosedLoop:
    """The simulated robot end to end: the rendered camera, perception, the driver's shot controller, the unit."""

    def __init__(self, scale: float, policy: str = DEFAULTS.policy, weights: str = '') -> None:
        from localizer.hand_eye import HandEye
        from weed_eval.perception import load_detector
        from weed_sim.camera import StereoCamera
        from weed_sim.laser import LaserUnit

        self.sim_camera = StereoCamera().scaled(scale)
        self.camera = self.sim_camera.stereo
        self.unit = LaserUnit()
        matrix = np.eye(4)
        matrix[:3, :3] = self.unit.rotation_camera.T
        matrix[:3, 3] = -self.unit.rotation_camera.T @ self.unit.position_camera
        self.hand_eye = HandEye(matrix)
        self.perception = Perception(self.hand_eye, load_detector(weights))
        reach = (-REACH_RAD, REACH_RAD)
        self.simulator = DeviceSimulator(heartbeat_timeout_s=WATCHDOG_S, max_on_time_s=1.0, pan_limits=reach,
                                         tilt_limits=reach).start()
        self.device = LaserDevice(self.simulator.port)
        self.device.open()
        info = self.device.handshake()
        self.settings = ControllerSettings(policy=policy, step_period_s=POLL_S, stale_after_s=STALE_AFTER_S)
        self.capture = (0, 0)   # the frame being processed: its stamp, and time.monotonic_ns() when it began
        self.controller = ShotController(self.settings, stamp_clock=self._stamp_now)
        # As the node does: the unit's pointing model, limited to the angles the device reports.
        self.controller.connected(PanTiltGeometry(pan_limits=info.pan_limits, tilt_limits=info.tilt_limits),
                                  info.slew_rate_rad_s)

    def _stamp_now(self) -> int:
        """Now on the frames' time base (the simulator's stamps): a frame is captured as its processing begins."""
        stamp_ns, began_ns = self.capture
        return stamp_ns + time.monotonic_ns() - began_ns

    def close(self) -> None:
        self.device.stop()
        self.device.close()
        self.simulator.stop()

    def trial(self, condition: str, seed: int, use_prediction: bool) -> Trial | None:
        """One scene: perceive its frames, hand the last one's targets to the controller, measure its first shot."""
        frames, velocity = self._frames(condition, seed)
        self.perception.reset()
        self.controller.settings = replace(self.settings, predict=use_prediction)
        self._arm()   # the tracker starts afresh with the scene: so does the controller, with no track shot
        targets, crops, processed_ns = [], [], 0
        for index, frame in enumerate(frames):
            self.capture = (frame.stamp_ns, time.monotonic_ns())
            result = self.perception(frame, self.camera)
            targets, crops = result.targets, result.crops
            processed_ns = time.monotonic_ns()
            if condition == 'switching' and index == 0:
                self.controller.receive(target_frame(frame.stamp_ns, targets, crops))
                for _ in self._shots():   # the first frame's weeds are shot: only the new one is left
                    pass
        if condition == 'conveyor':
            targets = [t for t in targets if np.any(t.velocity_laser)]   # a track seen once has no velocity yet
        self.controller.receive(target_frame(frames[-1].stamp_ns, targets, crops))
        shot = next(self._shots(), None)
        if shot is None:
            return None
        aim, fire, laser_on_s = shot
        while self.device.status().firing:   # let the shot end before the next trial
            time.sleep(POLL_S)
        target = next(t for t in targets if t.track_id == fire.track_id)
        processing_s = (processed_ns - self.capture[1]) / 1e9
        device_s = laser_on_s - processed_ns / 1e9
        elapsed_s = processing_s + device_s + fire.duration_s / 2   # capture to the middle of the shot
        return Trial(condition, use_prediction, seed, self._error(frames[-1], target, aim.angles, velocity, elapsed_s),
                     processing_s, device_s)

    def _arm(self) -> None:
        """Arm as the driver does: the controller's arming rules, ARM, and the controller starting afresh."""
        if not self.controller.may_arm(self.device.status()):
            raise RuntimeError(f'the simulated laser unit cannot be armed: {self.controller.fault[1]}')
        self.device.arm()
        self.controller.armed()

    def _shots(self):
        """Run the controller as the node does, until it has nothing left to shoot; yield each shot.

        Every POLL_S: read the device's status, step the controller, carry out its decision. Yields
        (the aim, the fire decision, when the laser came on in time.monotonic() s) for each shot.
        """
        aim = None
        while True:
            status = self.device.status()
            decision = self.controller.step(status, self.device.pending_faults())
            if isinstance(decision, Aim):
                self.device.aim(*decision.angles)
                aim = decision
            elif isinstance(decision, Fire):
                self.device.fire(decision.duration_s)
                yield aim, decision, [event.stamp for event in self.simulator.laser_log if event.on][-1]
            elif isinstance(decision, MakeSafe):
                self.device.stop()
                self.device.disarm()
                return
            elif self.controller.aiming_at is None and not status.firing:
                return
            time.sleep(POLL_S)

    def _frames(self, condition: str, seed: int):
        from weed_sim.sequences import conveyor_sequence, render_sequence, SequenceSpec, static_sequence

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


def target_frame(stamp_ns: int, targets, crops=()) -> TargetFrame:
    """The controller's view of the localizer's targets (and crops: its no-fire zones) of one frame."""
    def controller_target(t) -> Target:
        return Target(t.track_id, t.detection.score, t.position_laser, t.velocity_laser, t.detection.class_id,
                      t.detection.label, radius=t.depth.radius_m)

    return TargetFrame(stamp_ns, tuple(map(controller_target, targets)), tuple(map(controller_target, crops)))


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
        lines.append(f"| {r['condition']} | {'yes' if r['prediction'] else 'no'} | {r['trials']} | "
                     f"{r['success_%']:.1f} | "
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
        "settle and fire, as the driver's shot controller decides them. The paper's figures (real unit, real "
        'plants) are in the last column.', '',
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


def run(trials: int, scale: float, conditions=CONDITIONS, first_seed: int = 2000,
        policy: str = DEFAULTS.policy, weights: str = '') -> list[Trial]:
    loop = ClosedLoop(scale, policy, weights)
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
    p = argparse.ArgumentParser(prog='laser-verify', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--trials', type=int, default=30, help='trials per condition (and per prediction setting)')
    p.add_argument('--scale', type=float, default=0.5, help='camera resolution factor (1 = 1280x800)')
    p.add_argument('--conditions', nargs='+', choices=CONDITIONS, default=list(CONDITIONS))
    p.add_argument('--first-seed', type=int, default=2000, help='scene seed of the first trial of each condition')
    p.add_argument('--policy', choices=POLICIES, default=DEFAULTS.policy,
                   help="the driver's target choice (its `policy` parameter)")
    p.add_argument('--weights', default='', help='detector checkpoint (default: the shipped one)')
    p.add_argument('--output', type=Path, default=Path('runs/pointing'))
    args = p.parse_args(argv)
    trials = run(args.trials, args.scale, args.conditions, args.first_seed, args.policy, args.weights)
    rows = summary(trials)
    print('\n' + format_table(rows))
    args.output.mkdir(parents=True, exist_ok=True)
    (args.output / 'trials.json').write_text(json.dumps(
        {'summary': rows, 'trials': [{**asdict(t), 'response_s': t.response_s} for t in trials],
         'options': {k: str(v) for k, v in vars(args).items()}}, indent=2))
    (args.output / 'table12.md').write_text(table_markdown(rows, args.scale))
    plot_errors(trials, args.output / 'pointing_errors.png')
    print(f"\nwrote {args.output / 'trials.json'}, {args.output / 'table12.md'} and "
          f"{args.output / 'pointing_errors.png'}")
    return 0


def entry_point() -> None:
    sys.exit(main())

"""`field-trial`: the whole robot on a simulated field bed, closed loop, judged on the bed.

    ./ws run weed_eval field-trial --seed 8101 --speed 0.05 --duration 60 --output runs/trial

Starts the real graph under the graph runner, every node its own process on the wall clock: the
simulator's camera node (weed_sim: a field bed with crop rows and weeds moving under the camera, the
laser spot drawn where the device's beam is), the frame gate, detector, disparity, WLS, localizer and
laser driver in robot mode (keep-newest queues, one frame in flight), and the laser device simulator
on a pseudo-terminal, which reports every beam transition itself on /laser_sim/beam. A bag of it all
(but the camera's raw captures) goes to DIR/bag. Then the judge (weed_eval.field_judge) reads the
bed's ground truth and the beam's transitions from the bag and decides, through the simulated
unit's true geometry, where the beam fell on the moving bed: the dose on every weed's base, kills,
crop hits, wasted shots, the latency from capture to beam on. Writes DIR/report.md, DIR/map.png
(top view of the bed), DIR/trial.json; `--json` prints one JSON object as the last line.
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, field, replace
import json
import os
from pathlib import Path
import re
import sys
import threading
import time
from typing import Any

import numpy as np
from tqdm import tqdm

from weed_bag.errors import BagError
from weed_bag.reader import BagReader
from weed_bringup.pipeline import (BACKENDS, CameraSource, LASER_DRIVER, LASER_SIMULATOR, node_parameter,
                                   overrides_from, pipeline_graph, PipelineOptions)
from weed_common.ament import find_executable
from weed_common.diagnostics import COUNTER_SUFFIX
from weed_common.testing import reserved_domain_id
from weed_eval import field_judge
from weed_eval.field_map import plot_bed_map
from weed_eval.machine import cpu_model, load_average
from weed_eval.recorded_run import last_status_values
from weed_graph.config import GraphConfig, GraphConfigError
from weed_graph.supervisor import GraphRunner

BEAM_TOPIC = '/laser_sim/beam'
TRUTH_TOPIC = '/ground_truth/targets'
TARGETS_TOPIC = '/weeds/targets'
STATE_TOPIC = '/laser/state'
LIGHTS = ('sunny', 'overcast', 'rainy', 'night')
PROGRESS = re.compile(r'sim camera: frame (\d+) at ([\d.]+) s of ([\d.]+) s')
# The camera's topics are watched by the frame gate and the topic monitor before it starts.
CAMERA_SUBSCRIBERS = 2
DEVICE_LIMIT_RAD = 0.6        # the device simulator's pan and tilt limits (its default)
DETECTOR = 'detector'
KILL_RADII_MM = (3.0, 10.0)   # the report's other kill radii
DETECTORS = ('model', 'truth')


@dataclass(frozen=True)
class TrialOptions:
    """One trial: the bed, the camera, the graph's settings."""

    seed: int
    speed_m_s: float = 0.05
    duration_s: float = 60.0
    weeds_per_m2: float = 20.0
    light: str = 'overcast'
    backend: str = 'sgbm'
    height_m: float = 0.30
    scale: float = 0.5
    # The renderer shares this CPU with the pipeline (on the robot the camera has its own), so the
    # trial films at a rate it can render.
    camera_rate_hz: float = 5.0
    switch_after_s: float | None = None
    predict: bool = True
    # 'model': the detector node with its weights; 'truth': the simulator's truth in its place (true boxes
    # and bases), to tell what the detector costs from what the rest of the loop does.
    detector: str = 'model'
    weights: str = ''
    base_refiner: str = 'auto'   # the detector node's base_refiner
    hold_s: float = 3.0
    laser_position: tuple[float, float, float] = (0.06, 0.0, 0.0)
    # As on the robot, the bag keeps the images' and disparities' headers alone (their times), unless asked.
    record_images: bool = False
    overrides: dict[str, dict[str, Any]] = field(default_factory=dict)


def true_unit(options: TrialOptions):
    from weed_sim.laser import LaserUnit

    return LaserUnit(position_camera=np.asarray(options.laser_position, dtype=float))


def sim_camera(options: TrialOptions):
    from weed_sim.camera import StereoCamera

    return StereoCamera().scaled(options.scale).at(options.height_m)


def write_hand_eye(options: TrialOptions, path: Path) -> Path:
    """The localizer's hand-eye file: the simulated unit's true pose (calibration error is laser-calibrate's)."""
    from localizer.hand_eye import HandEye
    from weed_sim.export import LEFT_FRAME

    unit = true_unit(options)
    matrix = np.eye(4)
    matrix[:3, :3] = unit.rotation_camera.T
    matrix[:3, 3] = -unit.rotation_camera.T @ unit.position_camera
    HandEye(matrix, child_frame=LEFT_FRAME).save(path)
    return path


def trial_graph(options: TrialOptions, output: Path) -> GraphConfig:
    """The pipeline graph in robot mode with the simulator's camera in the player's place."""
    camera = CameraSource('weed_sim', 'sim_camera_node', {
        'seed': options.seed, 'speed_m_s': options.speed_m_s, 'duration_s': options.duration_s,
        'hold_s': options.hold_s, 'weeds_per_m2': options.weeds_per_m2, 'lighting': options.light,
        'height_m': options.height_m, 'scale': options.scale, 'rate_hz': options.camera_rate_hz,
        'switch_after_s': -1.0 if options.switch_after_s is None else options.switch_after_s,
        'laser_position': list(map(float, options.laser_position)), 'beam_topic': BEAM_TOPIC,
        'wait_for_subscribers': CAMERA_SUBSCRIBERS})
    hand_eye_file = str(write_hand_eye(options, output / 'hand_eye.yaml'))
    overrides: dict[str, dict[str, Any]] = {
        'localizer': {'hand_eye_file': hand_eye_file},
        'tf_publisher': {'hand_eye_file': hand_eye_file},     # the TF tree from the same calibration
        'laser_driver': {'predict': options.predict},
    }
    if options.detector == 'model':
        overrides[DETECTOR] = {'base_refiner': options.base_refiner}
        if options.weights:
            overrides[DETECTOR]['weights'] = options.weights
    for name, parameters in options.overrides.items():
        overrides.setdefault(name, {}).update(parameters)
    graph = pipeline_graph(PipelineOptions(output=output, camera=camera, backend=options.backend, lossless=False,
                                           overrides=overrides, record_images=options.record_images))
    graph.node(LASER_SIMULATOR).arguments += ['--beam-topic', BEAM_TOPIC]
    if options.detector == 'truth':
        detector = graph.node(DETECTOR)
        detector.package, detector.executable = 'weed_sim', 'truth_detector_node'
        detector.path = find_executable('weed_sim', 'truth_detector_node')
        detector.parameters = {'use_sim_time': False}
        detector.parameter_files = []
        detector.remappings = [('image', '/stereo/left/image_rect'), ('camera_info', '/stereo/left/camera_info')]
    return graph


def run_graph(graph: GraphConfig, options: TrialOptions, log_path: Path, progress: bool = True) -> int:
    """Run the graph to its end, its nodes' output to `log_path`, a progress bar over the bed's time."""
    bar = tqdm(total=round(options.duration_s, 1), desc='bed time', unit='s', disable=not progress,
               bar_format='{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]')
    lock = threading.Lock()
    with log_path.open('w') as log:
        def out(line: str) -> None:
            with lock:
                log.write(line + '\n')
                log.flush()
                found = PROGRESS.search(line)
                if found:
                    bar.n = min(float(found.group(2)), bar.total)
                    bar.refresh()
        status = GraphRunner(graph, out=out).run()
    bar.close()
    return status


def read_recording(bag_path: Path) -> dict[str, Any]:
    """What the judge needs from the recorded bag: the truth frames, the beam events, the target frames.

    'target_frames': (capture, receipt) times of each target array; 'seen': each as the driver got it
    (field_judge.SeenTargets); 'driver_counts': the counters of the driver's last /diagnostics status.
    """
    from rclpy.serialization import deserialize_message

    from laser_driver.node import target_frame
    from weed_msgs.msg import LaserBeam, LaserState, WeedTargetArray

    recorded = BagReader(bag_path)

    def stamp_ns(header) -> int:
        return header.stamp.sec * 1_000_000_000 + header.stamp.nanosec

    def messages(topic: str, kind):
        if topic not in recorded.topics:
            return []
        return [(message.log_time_ns, deserialize_message(message.data, kind))
                for message in recorded.messages([topic])]

    truth = []
    for _, array in messages(TRUTH_TOPIC, WeedTargetArray):
        plants = [(t.track_id - 1, t.label, is_weed, float(t.radius),
                   (t.position_camera.x, t.position_camera.y, t.position_camera.z))
                  for is_weed, group in ((True, array.targets), (False, array.crops)) for t in group]
        truth.append((stamp_ns(array.header), plants))
    beam = [(stamp_ns(m.header), m.on, float(m.pan), float(m.tilt), m.reason, float(m.pan_rate), float(m.tilt_rate))
            for _, m in messages(BEAM_TOPIC, LaserBeam)]
    arrays = messages(TARGETS_TOPIC, WeedTargetArray)
    targets = [(stamp_ns(array.header), received) for received, array in arrays]
    seen = [field_judge.SeenTargets(target_frame(array), tuple(
        np.array([t.position_camera.x, t.position_camera.y, t.position_camera.z]) for t in array.targets))
        for _, array in arrays]
    armed = any(state.armed for _, state in messages(STATE_TOPIC, LaserState))
    driver = next((values for name, values in last_status_values(recorded).items() if name.endswith(LASER_DRIVER)), {})
    return {'truth': truth, 'beam': beam, 'target_frames': targets, 'seen': seen, 'armed': armed,
            'driver_counts': {key.removesuffix(COUNTER_SUFFIX): int(value) for key, value in driver.items()
                              if key.endswith(COUNTER_SUFFIX)},
            'topics': {name: info.message_count for name, info in sorted(recorded.topics.items())}}


def judge_recording(recording: dict[str, Any], options: TrialOptions,
                    settings: field_judge.JudgeSettings = field_judge.JudgeSettings(),
                    causes: bool = True) -> field_judge.Verdict:
    """The judge's verdict on a recording; `causes`: also why each reachable weed lived (the slow part)."""
    if not recording['truth']:
        raise RuntimeError(f'the bag has no {TRUTH_TOPIC}: the simulator camera published no frame')
    stamps = [stamp for stamp, _ in recording['truth']]
    span = (min(stamps), max(stamps) + int(options.hold_s * 1e9))
    geometry = trial_geometry(options)
    plants = field_judge.plants_from_truth(recording['truth'])
    shots = field_judge.shots_from_beam(recording['beam'], span[1])
    return field_judge.judge(plants, shots, geometry, span, recording['target_frames'], settings,
                             recording['seen'] if causes else None)


def trial_geometry(options: TrialOptions) -> field_judge.TrialGeometry:
    limits = (-DEVICE_LIMIT_RAD, DEVICE_LIMIT_RAD)
    return field_judge.TrialGeometry(sim_camera(options), true_unit(options), options.speed_m_s, limits, limits)


def camera_rate(recording: dict[str, Any]) -> float | None:
    stamps = sorted(stamp for stamp, _ in recording['truth'])
    if len(stamps) < 2:
        return None
    return (len(stamps) - 1) / ((stamps[-1] - stamps[0]) / 1e9)


def kills_by_radius(recording: dict[str, Any], options: TrialOptions,
                    settings: field_judge.JudgeSettings) -> dict[float, int]:
    """Reachable weeds killed under other kill radii (mm): how much the verdict hangs on that one parameter."""
    return {radius_mm: judge_recording(recording, options, replace(settings, kill_radius_m=radius_mm / 1000),
                                       causes=False)
            .summary()['killed'] for radius_mm in KILL_RADII_MM}


def report_markdown(options: TrialOptions, summary: dict[str, Any], recording: dict[str, Any],
                    settings: field_judge.JudgeSettings, machine: dict[str, Any],
                    kills: dict[float, int]) -> str:
    rate = camera_rate(recording)
    frames = len(recording['truth'])
    processed = len(recording['target_frames'])
    bed = 'static bed' if options.speed_m_s == 0 else f'bed at {options.speed_m_s * 1000:g} mm/s'
    lines = [
        f'# Field trial: seed {options.seed}, {bed}, {options.duration_s:g} s', '',
        f'- Bed: {options.weeds_per_m2:g} weeds/m², 2 crop rows, {options.light} light'
        + (f', a weed placed {options.switch_after_s:g} s in' if options.switch_after_s is not None else ''),
        f'- Camera: {round(1280 * options.scale)}x{round(800 * options.scale)} at {options.height_m * 1000:g} mm, '
        f'nominal {options.camera_rate_hz:g} Hz, achieved {rate:.2f} Hz on the wall clock '
        f'({frames} captures; real time, not slowed: when rendering cannot keep up the camera skips capture '
        'instants, it never slows the bed)' if rate else '- Camera: fewer than two captures',
        f"- Pipeline: {'the true boxes and bases in place of the detector, ' if options.detector == 'truth' else ''}"
        f'{options.backend}, robot mode; {processed} of {frames} captures reached the localizer '
        '(the gate admits a frame once the detector and the disparity node are free)',
        f"- Laser: the driver's shot controller, prediction {'on' if options.predict else 'off'}; the judge "
        "uses the unit's true geometry and the device's own beam reports",
        f"- Machine: {machine.get('cpu', '?')}, {machine.get('cores', '?')} cores", '',
        '| weeds (reachable) | killed | crops | crop hits | shots | wasted | mean miss mm | weeds/min | '
        'latency median ms |',
        '| ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: | ---: |',
        f"| {summary['weeds']} | {summary['killed']} | {summary['crops']} | {summary['crop_hits']} | "
        f"{summary['shots']} | {summary['wasted_shots']} | {_fmt(summary['mean_miss_mm'])} | "
        f"{_fmt(summary['weeds_per_min'])} | {_fmt(summary['latency_median_ms'], 0)} |", '',
        f"A weed is killed when the beam's centre stays within {settings.kill_radius_m * 1000:g} mm of its base "
        f'for {settings.kill_dose_s * 1000:g} ms in all; a crop is hit by any on-time within '
        f'{settings.crop_margin_m * 1000:g} mm of its footprint; a shot is wasted when it doses no live weed. '
        "Reachable: the base in the image and within the unit's angle limits for "
        f"{settings.min_reachable_s:g} s or more, and not inside a crop's no-fire zone (footprint + margin: "
        f"{summary['weeds_near_crops']} weeds were, which the laser may not shoot).", '',
        'Killed with other kill radii: ' + ', '.join(f'{count} at {radius:g} mm' for radius, count in kills.items())
        + f" (of {summary['weeds']}).", '',
        'Reachable weeds not killed, why: ' + (', '.join(f'{count} {cause}' for cause, count
                                                         in summary['missed_because'].items() if count) or 'none')
        + " (a target: an aim point of the localizer's within "
        f"{settings.serve_radius_m * 1000:g} mm of the base; a crop's no-fire zone: the driver's clearance rule "
        "against the crops of the target's own frame).", '',
        "The driver's own counts (its last /diagnostics): "
        + (', '.join(f'{key} {value}' for key, value in sorted(recording['driver_counts'].items())) or 'none recorded')
        + '.', '',
        '![bed map](map.png)', '',
    ]
    return '\n'.join(lines)


def _fmt(value: float | None, digits: int = 1) -> str:
    return '-' if value is None else f'{value:.{digits}f}'


class TrialFailed(RuntimeError):
    """A trial whose graph did not run to its end; its report covers what ran until then."""


def run_trial(options: TrialOptions, output: Path, *, progress: bool = True,
              settings: field_judge.JudgeSettings = field_judge.JudgeSettings()) -> field_judge.Verdict:
    """Run one trial into `output`; returns the judge's verdict (its summary is the JSON line's object)."""
    if (output / 'bag').exists():   # the recorder would refuse it only once the graph runs
        raise RuntimeError(f'{output / "bag"} exists: choose a new --output, or remove it')
    output.mkdir(parents=True, exist_ok=True)
    graph = trial_graph(options, output)
    began = time.monotonic()
    # A trial's graph is a simulation: on a ROS domain of its own it can neither reach a robot's graph on
    # this machine nor another trial's (two trials on one domain would shoot at each other's targets).
    with reserved_domain_id() as domain_id:
        os.environ['ROS_DOMAIN_ID'] = str(domain_id)
        status = run_graph(graph, options, output / 'graph.log', progress)
    wall_s = time.monotonic() - began
    recording = read_recording(output / 'bag')
    if not recording['armed']:   # a trial without a laser measures nothing of it: say so, do not judge
        raise RuntimeError(f"the laser driver never reported itself armed on {STATE_TOPIC}: see {output / 'graph.log'}")
    verdict = judge_recording(recording, options, settings)
    summary = verdict.summary()
    machine = {'cpu': cpu_model(), 'cores': os.cpu_count(), 'load_average_1min_at_end': load_average()}
    kills = kills_by_radius(recording, options, settings)
    (output / 'report.md').write_text(report_markdown(options, summary, recording, settings, machine, kills))
    plot_bed_map(verdict, trial_geometry(options), output / 'map.png')
    (output / 'trial.json').write_text(json.dumps({
        'summary': summary, 'options': asdict(options),
        'settings': asdict(settings), 'graph_status': status, 'wall_s': wall_s,
        'killed_by_kill_radius_mm': kills, 'camera_rate_hz': camera_rate(recording), 'topics': recording['topics'],
        'driver_counts': recording['driver_counts'],
        'machine': machine,
        'verdict': verdict.as_dict()}, indent=2, default=str))
    if status != 0:   # judged and written (what ran is kept), but not a trial to quote
        raise TrialFailed(f'the graph stopped with status {status} ({summary["duration_s"]:.1f} s of '
                          f'{options.duration_s:g} s filmed): a node failed, see {output / "graph.log"}')
    return verdict


def parse_args(argv: list[str] | None) -> argparse.Namespace:
    p = argparse.ArgumentParser(prog='field-trial', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--seed', type=int, required=True, help='the bed (layout, plants, light, sensor noise)')
    p.add_argument('--speed', type=float, default=0.05, help='bed speed (m/s); 0 = static')
    p.add_argument('--duration', type=float, default=60.0, help='bed time the camera films (s)')
    p.add_argument('--weeds-per-m2', type=float, default=20.0)
    p.add_argument('--light', choices=LIGHTS, default='overcast')
    p.add_argument('--backend', choices=BACKENDS, default='sgbm', help='disparity backend')
    p.add_argument('--height', type=float, default=0.30, help='camera height above the ground (m)')
    p.add_argument('--scale', type=float, default=0.5, help='camera resolution factor (1 = 1280x800)')
    p.add_argument('--camera-rate', type=float, default=TrialOptions.camera_rate_hz, help='camera frame rate (Hz)')
    p.add_argument('--switch-after', type=float, default=None, metavar='S',
                   help="Table 12's switching: a new weed is placed on the bed after S seconds")
    p.add_argument('--no-predict', action='store_true', help="the driver's prediction of moving targets off")
    p.add_argument('--detector', choices=DETECTORS, default='model',
                   help="'truth': the simulator's true boxes and bases instead of the detector node")
    p.add_argument('--weights', default='', help='detector checkpoint (default: the shipped one)')
    p.add_argument('--base-refiner', default='auto',
                   help="the detector node's base_refiner: auto (the shipped one for the shipped detector), none, "
                        'or a checkpoint')
    p.add_argument('--kill-radius', type=float, default=field_judge.JudgeSettings.kill_radius_m, metavar='M',
                   help='a weed is killed by a dose within this distance of its base (m)')
    p.add_argument('--param', action='append', default=[], metavar='NODE.NAME=VALUE', type=node_parameter,
                   help="a node's parameter for this trial, VALUE read as YAML (e.g. laser_driver.crop_margin_m=0.03); "
                        'repeatable')
    p.add_argument('--record-images', action='store_true',
                   help="record the images and disparities whole (the robot's recording keeps their headers)")
    p.add_argument('--output', type=Path, required=True)
    p.add_argument('--json', action='store_true', help='print the summary as one JSON object on the last line')
    return p.parse_args(argv)


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    overrides = overrides_from(args.param)
    options = TrialOptions(seed=args.seed, speed_m_s=args.speed, duration_s=args.duration,
                           weeds_per_m2=args.weeds_per_m2, light=args.light, backend=args.backend,
                           height_m=args.height, scale=args.scale, camera_rate_hz=args.camera_rate,
                           switch_after_s=args.switch_after, predict=not args.no_predict, detector=args.detector,
                           weights=args.weights, base_refiner=args.base_refiner, overrides=overrides,
                           record_images=args.record_images)
    settings = field_judge.JudgeSettings(kill_radius_m=args.kill_radius)
    print(f'field-trial: seed {args.seed}, {args.speed * 1000:g} mm/s, {args.duration:g} s; the nodes log to '
          f'{args.output / "graph.log"}', flush=True)
    try:
        summary = run_trial(options, args.output, settings=settings).summary()
    except (BagError, GraphConfigError, RuntimeError) as exc:
        print(f'field-trial: error: {exc}', file=sys.stderr)
        return 1
    print((args.output / 'report.md').read_text())
    print(f'field-trial: wrote {args.output}/report.md, map.png, trial.json and the bag')
    if args.json:
        print(json.dumps(summary))
    return 0


def entry_point() -> None:
    sys.exit(main())

"""A short field trial through the whole graph: the beam kills weeds on a moving bed and spares the crops.

The detector is the simulator's truth here (`--detector truth`), so that what is asserted is the loop:
the camera node's moving bed, the frame gate, disparity, WLS, localizer with its tracks, the driver
node's prediction and no-fire zones, the device simulator's beam reports, the recording and the judge.
What the shipped detector does in the same trials is a command (docs/results.md, field trials).
"""
from __future__ import annotations

import json

import pytest
from rclpy.serialization import deserialize_message

from weed_bag.reader import BagReader
from weed_common.ament import find_executable
from weed_common.testing import Process
from weed_eval.field_trial import run_trial, TrialOptions
from weed_msgs.msg import LaserBeam, WeedTargetArray

SEED = 5   # a bed with weeds in reach outside the crops' zones


def test_a_short_trial_on_a_moving_bed_kills_weeds_and_hits_no_crop(env, tmp_path):
    trial = Process([find_executable('weed_eval', 'field-trial'), '--seed', str(SEED), '--speed', '0.03',
                     '--duration', '12', '--weeds-per-m2', '40', '--detector', 'truth',
                     '--output', tmp_path, '--json'], env)
    assert trial.wait(300) == 0, trial.output[-4000:]
    summary = json.loads(trial.output.strip().splitlines()[-1])
    assert {'weeds', 'killed', 'crops', 'crop_hits', 'shots', 'wasted_shots', 'mean_miss_mm', 'weeds_per_min',
            'latency_median_ms'} <= summary.keys()
    assert summary['weeds'] >= 2 and summary['crops'] >= 2
    assert summary['killed'] >= summary['weeds'] // 2, summary
    assert summary['crop_hits'] == 0, summary
    # Most shots land on a base; a weed cut by the image's border has its base outside it and is aimed at
    # its visible part's centre, which may miss.
    record = json.loads((tmp_path / 'trial.json').read_text())
    misses = [shot['miss_mm'] for shot in record['verdict']['shots']]
    assert summary['shots'] >= summary['killed'] and sum(m is not None and m < 5.0 for m in misses) >= 0.6 * len(misses)
    assert 0 < summary['latency_median_ms'] < 5000, summary
    # Every reachable weed left alive says why; the driver's own count of shots (its last status, up to a
    # second old) agrees with the device's beam reports.
    assert sum(summary['missed_because'].values()) == summary['weeds'] - summary['killed'], summary
    assert 0 <= summary['shots'] - record['driver_counts']['shots fired'] <= 2, record['driver_counts']
    # The bag holds what the judge read: the truth of every capture, the device's own beam reports in
    # on/off pairs with the angles, and the localizer's targets.
    recorded = BagReader(tmp_path / 'bag')
    truth = [deserialize_message(m.data, WeedTargetArray) for m in recorded.messages(['/ground_truth/targets'])]
    assert len(truth) >= 12 and all(t.crops or t.targets for t in truth)
    beam = [deserialize_message(m.data, LaserBeam) for m in recorded.messages(['/laser_sim/beam'])]
    assert [b.on for b in beam[:2]] == [True, False] and sum(b.on for b in beam) == summary['shots']
    # On the moving bed the driver sweeps: each shot's beam moves with the bed, and the device says so.
    assert all(b.pan_rate or b.tilt_rate for b in beam if b.on)
    assert record['driver_counts'].get('shots swept', 0) == record['driver_counts']['shots fired']
    assert recorded.topics['/weeds/targets'].message_count >= 3
    assert '/stereo/left/image_rect' in recorded.topics and '/camera/left/image_rect' not in recorded.topics
    # As on the robot: of the images, their headers (each admitted frame's stamp and receipt).
    assert recorded.topics['/stereo/left/image_rect'].type == 'std_msgs/msg/Header'
    report = (tmp_path / 'report.md').read_text()
    assert 'Field trial: seed 5' in report and 'achieved' in report
    assert (tmp_path / 'map.png').read_bytes()[:4] == b'\x89PNG'


def test_a_trial_refuses_an_output_with_a_bag(tmp_path):
    (tmp_path / 'bag').mkdir()
    with pytest.raises(RuntimeError, match='bag exists'):
        run_trial(TrialOptions(seed=1), tmp_path)

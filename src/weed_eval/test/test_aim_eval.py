"""aim-eval: fresh simulated scenes through the perception stages, aim points judged against the true bases."""
from __future__ import annotations

import json

from weed_eval.aim_eval import main


def test_true_boxes_and_bases_aim_near_the_base_and_never_at_a_crop(tmp_path, capsys):
    # Truth boxes with the true base as the keypoint: what is left is the localizer's geometry.
    assert main(['--seed', '5', '--scenes', '2', '--heights', '0.3', '--boxes', 'truth', '--scale', '0.5',
                 '--output', str(tmp_path), '--json']) == 0
    line = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    at = line['heights']['0.3']
    assert at['weeds'] >= 6 and at['found'] >= 0.8 * at['weeds']
    assert at['median_mm'] < 5 and at['within_5mm'] > 0.5
    assert line['crop_targets'] == 0
    report = json.loads((tmp_path / 'metrics.json').read_text())
    keypoint, canopy = (report['results']['0.3'][m]['refined'] for m in ('keypoint', 'canopy'))
    assert keypoint['median_mm'] < canopy['median_mm']     # the base keypoint beats the canopy centroid
    assert keypoint['aim_methods'].get('keypoint', 0) >= 0.8 * keypoint['found']
    assert (tmp_path / 'aim_errors.png').stat().st_size > 10_000 and '| 0.3 m | keypoint |' in (
        tmp_path / 'report.md').read_text()


def test_the_base_refiner_brings_the_detectors_aim_closer_to_the_base(tmp_path, capsys):
    # The shipped detector on the same fresh scenes, with its base refiner (the node's default) and without.
    medians = {}
    for refiner in ('auto', 'none'):
        assert main(['--seed', '11', '--scenes', '3', '--heights', '0.5', '--scale', '0.5', '--base-refiner', refiner,
                     '--output', str(tmp_path / refiner), '--json']) == 0
        at = json.loads(capsys.readouterr().out.strip().splitlines()[-1])['heights']['0.5']
        assert at['found'] >= 0.6 * at['weeds']
        medians[refiner] = at['median_mm']
    assert medians['auto'] < 0.8 * medians['none'], medians
    assert 'base refiner auto' in (tmp_path / 'auto' / 'report.md').read_text()

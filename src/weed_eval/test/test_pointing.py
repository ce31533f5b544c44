"""Table 12 from field-trial verdicts (laser-verify): which weeds count, success, errors, responses.

The field trials themselves run in test_field_trial.py; here the table is checked on verdicts made by hand.
"""
from __future__ import annotations

import json

import numpy as np
import pytest

from weed_eval.field_judge import BedPlant, JudgeSettings, PlantVerdict, Verdict
from weed_eval.pointing import Condition, format_table, PLAN, summary, weed_results

START_NS = 1_000_000_000


def weed(instance: int, *, seen_s: float = 0.0, reachable: bool = True, miss_mm: float | None = None,
         response_ms: float | None = None) -> PlantVerdict:
    plant = BedPlant(instance, 'crabgrass', True, 0.01, np.zeros(3), START_NS, START_NS + int(seen_s * 1e9))
    first = {} if miss_mm is None else {'first_shot': 0, 'first_shot_miss_mm': miss_mm,
                                        'first_shot_hit': miss_mm <= 20.0, 'response_ms': response_ms}
    return PlantVerdict(plant, 5.0 if reachable else 0.0, reachable, **first)


def verdict(*weeds: PlantVerdict) -> Verdict:
    return Verdict(list(weeds), [], (START_NS, START_NS + 20_000_000_000), JudgeSettings())


def test_every_reachable_weed_counts_and_one_never_shot_is_a_failure():
    static = PLAN[0]
    results = weed_results(static, 7, verdict(weed(1, miss_mm=4.0, response_ms=900.0),
                                              weed(2, miss_mm=30.0, response_ms=1500.0),
                                              weed(3), weed(4, reachable=False, miss_mm=1.0)))
    assert [r.error_mm for r in results] == [4.0, 30.0, None]
    (row,) = summary(results)
    assert row['condition'] == 'static' and row['weeds'] == 3 and row['shot'] == 2
    assert row['success_%'] == pytest.approx(100 / 3)
    assert row['mean_error_mm'] == pytest.approx(17.0) and row['max_error_mm'] == 30.0
    assert row['mean_response_ms'] == pytest.approx(1200.0)


def test_switching_counts_only_the_weed_placed_during_the_trial():
    switching = next(c for c in PLAN if c.name == 'switching')
    results = weed_results(switching, 7, verdict(weed(1, miss_mm=2.0, response_ms=800.0),
                                                 weed(2, seen_s=8.1, miss_mm=6.0, response_ms=1100.0)))
    assert [(r.error_mm, r.response_ms) for r in results] == [(6.0, 1100.0)]


def test_rows_keep_prediction_apart_and_print_beside_the_paper():
    with_prediction = Condition('conveyor', True, 0.05, 20.0)
    without = Condition('conveyor', False, 0.05, 20.0)
    results = (weed_results(without, 1, verdict(weed(1, miss_mm=45.0, response_ms=1000.0)))
               + weed_results(with_prediction, 1, verdict(weed(1, miss_mm=5.0, response_ms=1000.0))))
    rows = summary(results)
    assert [(r['prediction'], r['success_%']) for r in rows] == [(False, 0.0), (True, 100.0)]
    table = format_table(rows)
    assert '93.3 %' in table and '| conveyor | no | 1 (1) | 0.0 | 45.0 |' in table


def test_a_trial_whose_graph_failed_is_left_out_of_the_table_and_fails_the_command(tmp_path, monkeypatch, capsys):
    from weed_eval import field_trial, pointing

    def run_trial(options, output):
        if options.seed == 8202:
            raise field_trial.TrialFailed('the graph stopped with status 1: a node failed')
        return verdict(weed(1, miss_mm=3.0, response_ms=500.0))

    monkeypatch.setattr(field_trial, 'run_trial', run_trial)
    assert pointing.main(['--trials', '2', '--conditions', 'static', '--output', str(tmp_path)]) == 1
    assert 'static-8202: the graph stopped with status 1' in capsys.readouterr().err
    report = json.loads((tmp_path / 'trials.json').read_text())
    assert [w['seed'] for w in report['weeds']] == [8201] and len(report['failed_trials']) == 1


def test_the_bed_density_reaches_every_trial_and_defaults_to_the_field_trials(tmp_path, monkeypatch):
    from weed_eval import field_trial, pointing

    densities = []

    def run_trial(options, output):
        densities.append((options.switch_after_s is not None, options.weeds_per_m2))
        return verdict(weed(1, miss_mm=3.0, response_ms=500.0))

    monkeypatch.setattr(field_trial, 'run_trial', run_trial)
    assert pointing.main(['--trials', '1', '--conditions', 'static', 'switching', '--weeds-per-m2', '80',
                          '--output', str(tmp_path / 'dense')]) == 0
    assert densities == [(False, 80.0), (True, 80.0)]
    densities.clear()
    assert pointing.main(['--trials', '1', '--conditions', 'static', '--output', str(tmp_path / 'default')]) == 0
    assert densities == [(False, field_trial.TrialOptions(seed=0).weeds_per_m2)]

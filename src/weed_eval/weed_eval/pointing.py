"""`laser-verify`: the paper's Table 12 (dynamic pointing), from field trials through the driver node.

    ./ws run weed_eval laser-verify --trials 3 --first-seed 8201 --output runs/pointing

A front end of `field-trial`: per condition it runs `--trials` field trials (the real graph, every
node its own process, the laser driver node shooting at the device simulator over a pseudo-terminal,
the judge reading the device's own beam reports) on beds seeded `--first-seed`, +1, ... and takes
Table 12's figures from every reachable weed of every trial:
- error: the miss of the first shot that served the weed, at the middle of the shot, on the weed's
  ground plane, against its true base (where the moving bed had carried it by then); a hit is within
  20 mm, as the paper's criterion. A reachable weed that no shot served counts as a failure.
- response: from the weed's first capture (for switching, the capture where the placed weed first
  shows) to its first shot's beam coming on: the graph's latency, the driver's choice and the unit's
  slew, settle and fire, all as they happen.
Conditions: `static` (a static bed), `switching` (a static bed on which a new weed is placed after
SWITCH_AFTER_S; only the placed weeds count), `conveyor` (the bed at 50 mm/s, with and without the
driver's prediction). Prints the table beside the paper's; writes trials.json, table12.md and
pointing_errors.png.
"""
from __future__ import annotations

import argparse
from dataclasses import asdict, dataclass, replace
import json
from pathlib import Path
import sys

import numpy as np

from weed_eval.field_judge import HIT_RADIUS_M, Verdict

CONDITIONS = ('static', 'switching', 'conveyor')
PAPER = {'static': None, 'switching': (96.7, 6.8, 11.5, 185), 'conveyor': (93.3, 9.4, 16.8, 236)}
CONVEYOR_SPEED_M_S = 0.05
SWITCH_AFTER_S = 8.0


@dataclass(frozen=True)
class Condition:
    """One row of Table 12: the bed's motion, the driver's prediction, how long each trial films."""

    name: str
    predict: bool
    speed_m_s: float
    duration_s: float
    switch_after_s: float | None = None


PLAN = (Condition('static', True, 0.0, 12.0), Condition('switching', True, 0.0, 16.0, SWITCH_AFTER_S),
        Condition('conveyor', False, CONVEYOR_SPEED_M_S, 20.0), Condition('conveyor', True, CONVEYOR_SPEED_M_S, 20.0))


@dataclass(frozen=True)
class WeedResult:
    """Table 12's view of one reachable weed of one trial."""

    condition: str
    predict: bool
    seed: int
    label: str
    error_mm: float | None      # its first shot's miss; None when no shot served it
    response_ms: float | None


def weed_results(condition: Condition, seed: int, verdict: Verdict) -> list[WeedResult]:
    """The reachable weeds of one trial; for switching only the weeds placed during the trial."""
    start_ns = verdict.span[0]
    chosen = [w for w in verdict.weeds if w.reachable
              and (condition.switch_after_s is None or w.plant.first_seen_ns > start_ns)]
    return [WeedResult(condition.name, condition.predict, seed, w.plant.label, w.first_shot_miss_mm, w.response_ms)
            for w in chosen]


def summary(results: list[WeedResult]) -> list[dict]:
    rows = []
    for condition in CONDITIONS:
        for use_prediction in (False, True):
            chosen = [r for r in results if r.condition == condition and r.predict == use_prediction]
            if not chosen:
                continue
            errors = np.array([r.error_mm for r in chosen if r.error_mm is not None])
            responses = [r.response_ms for r in chosen if r.response_ms is not None]
            hits = int(np.sum(errors <= HIT_RADIUS_M * 1000)) if len(errors) else 0
            rows.append({'condition': condition, 'prediction': use_prediction, 'weeds': len(chosen),
                         'shot': len(errors), 'success_%': 100.0 * hits / len(chosen),
                         'mean_error_mm': float(errors.mean()) if len(errors) else None,
                         'max_error_mm': float(errors.max()) if len(errors) else None,
                         'mean_response_ms': float(np.mean(responses)) if responses else None})
    return rows


def _fmt(value: float | None, digits: int = 1) -> str:
    return '-' if value is None else f'{value:.{digits}f}'


def format_table(rows: list[dict]) -> str:
    lines = ['| condition | prediction | weeds (shot) | success % | mean error mm | max error mm | '
             'mean response ms | paper |',
             '| --- | --- | ---: | ---: | ---: | ---: | ---: | --- |']
    for r in rows:
        paper = PAPER[r['condition']]
        paper_figures = f'{paper[0]} %, {paper[1]} / {paper[2]} mm, {paper[3]} ms' if paper else ''
        lines.append(f"| {r['condition']} | {'yes' if r['prediction'] else 'no'} | {r['weeds']} ({r['shot']}) | "
                     f"{r['success_%']:.1f} | {_fmt(r['mean_error_mm'])} | {_fmt(r['max_error_mm'])} | "
                     f"{_fmt(r['mean_response_ms'], 0)} | {paper_figures} |")
    return '\n'.join(lines)


def table_markdown(rows: list[dict], scale: float, seeds: list[int]) -> str:
    """Table 12 as a markdown fragment, with what it was measured on."""
    return '\n'.join([
        '### Table 12: dynamic pointing (field trials through the driver node)', '',
        f'Field trials on simulated beds (seeds {", ".join(map(str, seeds))}), camera at '
        f'{round(1280 * scale)}x{round(800 * scale)}, the whole graph on this CPU in real time, the laser driver '
        'node and the device simulator on a pseudo-terminal. Per reachable weed: the miss of its first shot at '
        "the middle of the shot (a hit within 20 mm, the paper's criterion; a weed never shot is a failure) and "
        "the response from its first capture to the beam coming on. The paper's figures (real unit, real "
        'plants, 30 trials each) are in the last column: ' + paper_text() + '.', '',
        format_table(rows), '', '![pointing errors](pointing_errors.png)', '',
    ])


def paper_text() -> str:
    return '; '.join(f'{condition} {figures[0]} %, {figures[1]} / {figures[2]} mm, {figures[3]} ms'
                     for condition, figures in PAPER.items() if figures)


def plot_errors(results: list[WeedResult], path: Path) -> None:
    """Each weed's first-shot miss per condition, with the 20 mm hit radius."""
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    groups = [(f"{c}{' + prediction' if p and c == 'conveyor' else ''}",
               [r.error_mm for r in results if r.condition == c and r.predict == p and r.error_mm is not None])
              for c in CONDITIONS for p in (False, True)]
    groups = [(name, errors) for name, errors in groups if errors]
    figure, axes = plt.subplots(figsize=(7, 4))
    for k, (name, errors) in enumerate(groups):
        jitter = np.random.default_rng(k).uniform(-0.15, 0.15, len(errors))
        axes.scatter(np.full(len(errors), k) + jitter, errors, s=14, alpha=0.7)
    axes.axhline(HIT_RADIUS_M * 1000, color='red', linestyle='--', label='hit radius (20 mm)')
    axes.set_xticks(range(len(groups)), [name for name, _ in groups])
    axes.set_ylabel('first-shot miss (mm)')
    axes.set_title('Pointing error per weed (field trials)')
    axes.legend()
    figure.tight_layout()
    figure.savefig(path, dpi=120)
    plt.close(figure)


def run(trials: int, output: Path, *, scale: float = 0.5, conditions=CONDITIONS, first_seed: int = 8201,
        policy: str = '', weights: str = '', base_refiner: str = 'auto',
        duration_s: float | None = None, weeds_per_m2: float | None = None) -> tuple[list[WeedResult], list[str]]:
    """Run the plan's field trials into output/<condition>[-nopredict]-<seed>.

    Returns every weed's result and the trials whose graph failed (name: why; their weeds are left out).
    duration_s: every trial's bed time instead of the plan's (a switching weed is then placed halfway).
    weeds_per_m2: every bed's weed density instead of the field trial's default.
    """
    from weed_eval.field_trial import run_trial, TrialFailed, TrialOptions

    results: list[WeedResult] = []
    failed: list[str] = []
    overrides = {'laser_driver': {'policy': policy}} if policy else {}
    density = {} if weeds_per_m2 is None else {'weeds_per_m2': weeds_per_m2}
    for condition in (c for c in PLAN if c.name in conditions):
        if duration_s is not None:
            condition = replace(condition, duration_s=duration_s,
                                switch_after_s=None if condition.switch_after_s is None else duration_s / 2)
        for seed in range(first_seed, first_seed + trials):
            name = f"{condition.name}{'' if condition.predict else '-nopredict'}-{seed}"
            options = TrialOptions(seed=seed, speed_m_s=condition.speed_m_s, duration_s=condition.duration_s,
                                   scale=scale, switch_after_s=condition.switch_after_s, predict=condition.predict,
                                   weights=weights, base_refiner=base_refiner, overrides=overrides, **density)
            print(f'laser-verify: {name}', flush=True)
            try:
                results.extend(weed_results(condition, seed, run_trial(options, output / name)))
            except TrialFailed as exc:   # the table is not taken from a trial cut short
                failed.append(f'{name}: {exc}')
                print(f'laser-verify: {name} failed: {exc}', file=sys.stderr, flush=True)
    return results, failed


def main(argv: list[str] | None = None) -> int:
    from laser_driver.targeting import POLICIES

    p = argparse.ArgumentParser(prog='laser-verify', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--trials', type=int, default=3, help='field trials per condition (and per prediction setting)')
    p.add_argument('--scale', type=float, default=0.5, help='camera resolution factor (1 = 1280x800)')
    p.add_argument('--conditions', nargs='+', choices=CONDITIONS, default=list(CONDITIONS))
    p.add_argument('--first-seed', type=int, default=8201, help='bed seed of the first trial of each condition')
    p.add_argument('--duration', type=float, default=None, metavar='S',
                   help="bed time of every trial (default: each condition's own; switching places its weed halfway)")
    p.add_argument('--weeds-per-m2', type=float, default=None, metavar='D',
                   help="every bed's weed density (default: the field trial's; a denser bed puts more weeds "
                        'within reach of a static unit)')
    p.add_argument('--policy', choices=POLICIES, default='', help="the driver's target choice (default: its own)")
    p.add_argument('--weights', default='', help='detector checkpoint (default: the shipped one)')
    p.add_argument('--base-refiner', default='auto',
                   help="the detector node's base_refiner: auto (the shipped one for the shipped detector), none, "
                        'or a checkpoint')
    p.add_argument('--output', type=Path, default=Path('runs/pointing'))
    args = p.parse_args(argv)
    args.output.mkdir(parents=True, exist_ok=True)
    results, failed = run(args.trials, args.output, scale=args.scale, conditions=args.conditions,
                          first_seed=args.first_seed, policy=args.policy, weights=args.weights,
                          base_refiner=args.base_refiner, duration_s=args.duration, weeds_per_m2=args.weeds_per_m2)
    rows = summary(results)
    print('\n' + format_table(rows))
    seeds = list(range(args.first_seed, args.first_seed + args.trials))
    (args.output / 'trials.json').write_text(json.dumps(
        {'summary': rows, 'weeds': [asdict(r) for r in results], 'failed_trials': failed,
         'options': {k: str(v) for k, v in vars(args).items()}}, indent=2))
    (args.output / 'table12.md').write_text(table_markdown(rows, args.scale, seeds))
    plot_errors(results, args.output / 'pointing_errors.png')
    print(f"\nwrote {args.output / 'trials.json'}, {args.output / 'table12.md'} and "
          f"{args.output / 'pointing_errors.png'}")
    if failed:
        print(f'laser-verify: {len(failed)} trial(s) failed and are not in the table:\n  ' + '\n  '.join(failed),
              file=sys.stderr)
        return 1
    return 0


def entry_point() -> None:
    sys.exit(main())

"""`eval-report`: the paper's tables regenerated on simulated data, in one command.

    ./ws run weed_eval eval-report --output runs/report          # about an hour on 2 CPU cores
    ./ws run weed_eval eval-report --output /tmp/r --quick       # a few minutes: every step, tiny budgets

Runs each measuring tool of the workspace as its own process, in order, and gathers what they
write into `OUTPUT/report.md` (with their PNG plots beside it):

- data: the simulator renders the stereo bags (`sim bags --large`) and a detector dataset
  (`sim yolo`) under `--data`; both are reused when already there;
- Tables 3, 4 and 7: `weed-detector ablation` trains and evaluates the detector's configurations
  with one recipe and budget (finished ones are reused, so a re-run resumes);
- Table 5: `weed-detector baselines` trains torchvision's SSDlite, Faster R-CNN and RetinaNet
  with the ablation's data, recipe and budget, beside its YOLOv8n and MCS-YOLOv8 runs;
- Table 8: `weed-detector cam`, KPCA-CAM attention of the ablation's YOLOv8n and MCS-YOLOv8;
- Tables 9 and 11: `localizer-accuracy` on the static and board bags;
- Table 10: `pipeline-bench`, the whole node graph on the conveyor bag, once per backend;
- Table 12: `laser-verify`, closed-loop pointing on the simulator.

Every figure in the report is one those tools measured in this run (or in the run whose
outputs it reused, which the step list says); the report states the hardware, and that the
data is simulated while the paper's is real.
"""
from __future__ import annotations

import argparse
from dataclasses import dataclass, field
import os
from pathlib import Path
import platform
import re
import shlex
import subprocess
import sys
import time

from weed_common.ament import find_executable
from weed_eval.machine import cpu_model

_IMAGE_LINK = re.compile(r'(!\[[^\]]*\]\()([^)]+)(\))')


@dataclass
class Step:
    """One tool run: its command, the folder it writes, and the markdown fragments it leaves there."""

    name: str
    package: str
    executable: str
    arguments: list[str]
    folder: Path
    fragments: list[str] = field(default_factory=list)
    done_when: str = ''            # a file (in `folder`) whose presence means the step already ran
    # Plots (in `folder`) shown after its fragments when they do not link them; None: every PNG
    # there. Steps sharing a folder name their own.
    images: list[str] | None = None

    def command(self) -> list[str]:
        return [str(find_executable(self.package, self.executable)), *self.arguments]

    def user_command(self) -> str:
        """The step as a user would type it."""
        return shlex.join(['./ws', 'run', self.package, self.executable, *self.arguments])


@dataclass
class StepResult:
    step: Step
    status: int
    seconds: float
    reused: bool


@dataclass(frozen=True)
class Budget:
    """How much work each tool does: the full report's, or the smoke run's (`--quick`)."""

    bag_scale: float = 1.0
    bag_frames: int | None = None              # frames of every simulated sequence (None: sim bags' own)
    pipeline_passes: int = 1                   # Table 10 plays the conveyor bag this many times (--loop)
    # About 30 minutes of training on 2 CPU cores for the nine configurations: 400 training
    # images, 10 epochs of 50 steps. Far from the paper's 300 epochs at 640 on a GPU, but past
    # the point where the models detect anything (8 epochs of 12 steps left every mAP at 0).
    detector_scenes: int = 500
    detector_scale: float = 0.5
    detector_epochs: int = 10
    detector_imgsz: int = 256
    detector_batch: int = 8
    attention_images: int = 30
    trials: int = 3                            # field trials per Table 12 condition
    pointing_scale: float = 0.5
    pointing_duration_s: float | None = None   # bed time of each field trial (None: laser-verify's own)
    pointing_conditions: tuple[str, ...] = ()  # Table 12's conditions to run (none named: all)


QUICK = Budget(bag_scale=0.25, bag_frames=2, pipeline_passes=5, detector_scenes=8, detector_scale=0.25,
               detector_epochs=1, detector_imgsz=64, detector_batch=4, attention_images=2, trials=1,
               pointing_scale=0.25, pointing_duration_s=8.0, pointing_conditions=('switching',))


def plan(output: Path, data: Path, budget: Budget, backends: list[str]) -> list[Step]:
    bags, yolo = data / 'bags', data / 'yolo'
    steps = [
        Step('simulated bags', 'weed_sim', 'sim',
             ['bags', '--large', '--out', str(bags), '--scale', f'{budget.bag_scale:g}',
              *(['--frames', str(budget.bag_frames)] if budget.bag_frames else [])], bags,
             done_when='sim_conveyor_50mm_s/metadata.yaml'),
        Step('simulated detector dataset', 'weed_sim', 'sim',
             ['yolo', '--scenes', str(budget.detector_scenes), '--scale', f'{budget.detector_scale:g}',
              '--out', str(yolo)], yolo, done_when='data.yaml'),
        Step('Tables 3, 4, 7: detector ablation', 'weed_detector', 'weed-detector',
             ['ablation', '--data', str(yolo / 'data.yaml'), '--output', str(output / 'detector'),
              '--epochs', str(budget.detector_epochs), '--imgsz', str(budget.detector_imgsz),
              '--batch', str(budget.detector_batch), '--workers', '1'],
             output / 'detector', ['tables.md'], images=['ablation.png']),
        # In the ablation's folder: its YOLOv8n and MCS-YOLOv8 runs are reused, not trained again.
        Step('Table 5: detectors compared', 'weed_detector', 'weed-detector',
             ['baselines', '--data', str(yolo / 'data.yaml'), '--output', str(output / 'detector'),
              '--epochs', str(budget.detector_epochs), '--imgsz', str(budget.detector_imgsz),
              '--batch', str(budget.detector_batch), '--workers', '1'],
             output / 'detector', ['table5.md'], images=['table5.png']),
        # The ablation's YOLOv8n and MCS-YOLOv8 runs: the same data, recipe and budget.
        Step('Table 8: KPCA-CAM attention', 'weed_detector', 'weed-detector',
             ['cam', '--weights', str(output / 'detector' / 'yolov8n' / 'best.pt'),
              str(output / 'detector' / 'MCS' / 'best.pt'), '--data', str(yolo / 'data.yaml'),
              '--limit', str(budget.attention_images), '--output', str(output / 'attention')],
             output / 'attention', ['table8.md']),
        Step('Tables 9, 11: depth and static target accuracy', 'weed_eval', 'localizer-accuracy',
             ['--bags', str(bags), '--output', str(output / 'accuracy')], output / 'accuracy', ['tables.md']),
    ]
    for backend in backends:
        # RAFT-Stereo's shipped weights were trained at 640x400; a frame takes tens of seconds on a
        # CPU, so the graph is given a minute after the last frame to finish the ones in flight.
        extra = ['--processing-scale', '0.5'] if backend == 'raft' and budget.bag_scale > 0.5 else []
        extra += ['--drain', '60'] if backend == 'raft' else []
        extra += ['--loop', str(budget.pipeline_passes)] if budget.pipeline_passes > 1 else []
        steps.append(Step(f'Table 10: pipeline timing, {backend}', 'weed_eval', 'pipeline-bench',
                          ['--bag', str(bags / 'sim_conveyor_50mm_s'), '--backend', backend,
                           '--output', str(output / f'pipeline_{backend}'), *extra],
                          output / f'pipeline_{backend}', ['table10.md']))
    trials = ['--duration', f'{budget.pointing_duration_s:g}'] if budget.pointing_duration_s else []
    trials += ['--conditions', *budget.pointing_conditions] if budget.pointing_conditions else []
    steps.append(Step('Table 12: dynamic pointing', 'weed_eval', 'laser-verify',
                      ['--trials', str(budget.trials), '--scale', f'{budget.pointing_scale:g}', *trials,
                       '--output', str(output / 'pointing')], output / 'pointing', ['table12.md']))
    return steps


def run_step(step: Step, log_folder: Path) -> StepResult:
    """Run a step's tool, its output to the terminal and to a log; skip data that is already there."""
    if step.done_when and (step.folder / step.done_when).is_file():
        print(f'[eval-report] {step.name}: reusing {step.folder}', flush=True)
        return StepResult(step, 0, 0.0, reused=True)
    print(f'[eval-report] {step.name}: {shlex.join(step.command())}', flush=True)
    log_path = log_folder / (re.sub(r'[^A-Za-z0-9]+', '_', step.name).strip('_') + '.log')
    started = time.monotonic()
    with log_path.open('w') as log, subprocess.Popen(step.command(), stdout=subprocess.PIPE,
                                                     stderr=subprocess.STDOUT, text=True) as process:
        for line in process.stdout:
            sys.stdout.write(line)
            log.write(line)
    return StepResult(step, process.returncode, time.monotonic() - started, reused=False)


def hardware() -> list[str]:
    """The machine the figures were measured on."""
    import torch

    cpu = cpu_model()
    memory_kb = next((int(line.split()[1]) for line in Path('/proc/meminfo').read_text().splitlines()
                      if line.startswith('MemTotal')), 0)
    gpu = torch.cuda.get_device_name(0) if torch.cuda.is_available() else 'none used'
    return [f'- CPU: {cpu}, {os.cpu_count()} cores available to this process; memory {memory_kb / 2**20:.0f} GiB',
            f'- GPU: {gpu}',
            f'- software: Python {platform.python_version()}, torch {torch.__version__}, {platform.platform()}']


def inline_fragment(step: Step, output: Path, name: str) -> str:
    """A tool's markdown fragment, its image links made relative to the report."""
    text = (step.folder / name).read_text()
    prefix = step.folder.relative_to(output) if step.folder.is_relative_to(output) else step.folder
    linked: set[str] = set()

    def relink(match: re.Match) -> str:
        target = match.group(2)
        if '://' in target or target.startswith('/'):
            return match.group(0)
        linked.add(target)
        return f'{match.group(1)}{prefix}/{target}{match.group(3)}'

    text = _IMAGE_LINK.sub(relink, text)
    shown = step.images if step.images is not None else [p.name for p in step.folder.glob('*.png')]
    unlinked = sorted(name for name in shown if name not in linked and (step.folder / name).is_file())
    return text.rstrip() + '\n' + ''.join(f'\n![{p}]({prefix}/{p})\n' for p in unlinked)


def report_markdown(results: list[StepResult], output: Path, budget: Budget, quick: bool) -> str:
    lines = [
        "# weedbot evaluation report: the paper's tables on simulated data", '',
        f'Written {time.strftime("%Y-%m-%d %H:%M")} by `eval-report{" --quick" if quick else ""}`. '
        '**All our figures are measured on simulated data** (the weed_sim renderer: stereo pairs, plants '
        "and laser unit with exact ground truth), on the hardware below; the paper's figures beside them "
        'are from real photos, a real camera and laser unit, on an RTX 4060 desktop and an EAT230 edge '
        'controller. Compare orders of magnitude and trends, not digits.'
        + (' This is a smoke run (`--quick`): tiny images, data and training; its figures mean nothing.'
           if quick else ''), '',
        '## Hardware', '', *hardware(), '',
        '## Steps', '',
        '| step | command | wall time | status |', '| --- | --- | ---: | --- |',
    ]
    for r in results:
        status = 'reused earlier output' if r.reused else ('ok' if r.status == 0 else f'failed ({r.status})')
        lines.append(f'| {r.step.name} | `{r.step.user_command()}` '
                     f'| {r.seconds:.0f} s | {status} |')
    lines += ['', f'Budget: {budget}', '']
    for r in results:
        for name in r.step.fragments:
            if r.status == 0 and (r.step.folder / name).is_file():
                lines += [inline_fragment(r.step, output, name), '']
            else:
                lines += [f'### {r.step.name}', '', 'Not available: the step failed (see `logs/`).', '']
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='eval-report', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--output', type=Path, default=Path('runs/report'), help='folder of report.md and its parts')
    parser.add_argument('--data', type=Path, default=None, help='simulated data folder (default: OUTPUT/data); '
                                                                'reused when present')
    parser.add_argument('--quick', action='store_true', help='tiny budgets: checks that every step runs')
    parser.add_argument('--backends', nargs='+', choices=('sgbm', 'raft'), default=['sgbm', 'raft'],
                        help='disparity backends of Table 10')
    parser.add_argument('--detector-epochs', type=int, default=None, help="override the budget's epochs")
    parser.add_argument('--trials', type=int, default=None, help="override the budget's pointing trials")
    args = parser.parse_args(argv)

    budget = QUICK if args.quick else Budget()
    overrides = {k: v for k, v in (('detector_epochs', args.detector_epochs), ('trials', args.trials)) if v}
    budget = Budget(**{**budget.__dict__, **overrides})
    output = args.output.resolve()
    (output / 'logs').mkdir(parents=True, exist_ok=True)
    steps = plan(output, (args.data or output / 'data').resolve(), budget, args.backends)
    results = []
    for step in steps:
        result = run_step(step, output / 'logs')
        results.append(result)
        if result.status != 0 and step.done_when:
            print(f'[eval-report] error: {step.name} failed (status {result.status}); the later steps need its data',
                  file=sys.stderr)
            break
    (output / 'report.md').write_text(report_markdown(results, output, budget, args.quick))
    failed = [r.step.name for r in results if r.status != 0]
    print(f"[eval-report] wrote {output / 'report.md'}"
          + (f"; failed: {', '.join(failed)}" if failed else ''), flush=True)
    return 1 if failed or len(results) < len(steps) else 0


def entry_point() -> None:
    sys.exit(main())

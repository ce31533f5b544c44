"""`weed-detector ablation`: the paper's Tables 3, 4 and 7 from one recipe and budget.

Each configuration is trained once by `train()` into OUTPUT/<variant>/, its best
checkpoint evaluated on the val split by the COCO protocol (`evaluate.validate`), and
the three tables written beside the paper's figures (ablation.json, tables.md,
ablation.png). S changes only the loss, and the loss of every configuration without S
is YOLOv8's CIoU (`loss.DetectionLoss`), so Table 4's CIoU row on the M + C structure
is Table 3's M + C run and its Shape-IoU row is M + C + S: nine runs fill three tables.
A variant whose finished checkpoint is already there is not trained again; one that
was interrupted resumes from its last validated epoch.
"""
from __future__ import annotations

from dataclasses import asdict, dataclass, replace
import json
from pathlib import Path
import time
from typing import Callable

import matplotlib
import numpy as np
import torch

from weed_detector import checkpoint
from weed_detector.complexity import gflops, parameter_count
from weed_detector.data import YoloDataset
from weed_detector.evaluate import validate
from weed_detector.loss import DetectionLoss
from weed_detector.models.yolo import ABLATION_FLAGS
from weed_detector.train import train, TrainOptions

matplotlib.use('Agg')  # files only: no display on robots and CI
import matplotlib.pyplot as plt  # noqa: E402, I100 (after the backend choice)

CONFIDENCE = 0.25  # of precision and recall, as `weed-detector val` reports them
PAPER_IMAGE_SIZE = 640
# Options that change what a run learns; a checkpoint trained with other values is not reused.
# (Workers, threads and the device change only how fast it trains.)
RUN_ONLY_FIELDS = ('output', 'resume', 'workers', 'threads', 'device')
# What each variant sets itself; the rest of the recipe is the budget they share.
VARIANT_FIELDS = ('model', 'box_loss')


@dataclass(frozen=True)
class Variant:
    name: str                    # folder under the output, and the --variants key
    label: str                   # the paper's row name
    model: str                   # train's --model: yolov8n or ablation modules on it
    box_loss: str | None = None  # None: the configuration's own (Shape-IoU with S, CIoU otherwise)


VARIANTS = (
    Variant('yolov8n', 'YOLOv8n', 'yolov8n'), Variant('M', '+M', 'M'), Variant('C', '+C', 'C'),
    Variant('S', '+S', 'S'), Variant('MC', 'M + C', 'MC'), Variant('MS', 'M + S', 'MS'),
    Variant('MCS', 'M + C + S', 'MCS'),
    Variant('MC-giou', 'M + C, GIoU', 'MC', 'giou'), Variant('MC-diou', 'M + C, DIoU', 'MC', 'diou'),
)
VARIANT_NAMES = tuple(v.name for v in VARIANTS)

# The paper's figures in its own units (percent, G, M, MB); keys as our records'.
PAPER_TABLE3 = {
    name: dict(zip(('map50', 'map50_95', 'gflops_640', 'params', 'file_size_mb', 'precision', 'recall'), row))
    for name, row in (('yolov8n', (92.1, 62.3, 8.1, 3.00, 6.3, 90.4, 88.5)),
                      ('M', (92.0, 62.0, 4.1, 1.52, 3.3, 90.1, 88.0)),
                      ('C', (93.0, 63.1, 8.3, 3.08, 6.5, 91.8, 89.2)),
                      ('S', (92.9, 63.5, 8.1, 3.00, 6.3, 92.2, 89.5)),
                      ('MC', (93.3, 63.9, 4.3, 1.60, 3.5, 91.9, 88.8)),
                      ('MS', (93.5, 64.2, 4.1, 1.52, 3.3, 92.5, 89.3)),
                      ('MCS', (94.1, 65.0, 4.3, 1.60, 3.5, 93.5, 90.2)))}
# Table 4: (the paper's loss name, our run of that configuration, its figures).
PAPER_TABLE4 = tuple(
    (loss, name, dict(zip(('map50', 'map50_95', 'precision', 'recall', 'params', 'gflops_640'), row)))
    for loss, name, row in (('GIoU', 'MC-giou', (93.5, 64.0, 92.4, 89.2, 1.60, 4.3)),
                            ('DIoU', 'MC-diou', (93.7, 64.2, 92.7, 89.5, 1.60, 4.3)),
                            ('CIoU', 'MC', (93.8, 64.4, 93.0, 89.7, 1.60, 4.3)),
                            ('Shape-IoU', 'MCS', (94.1, 65.0, 93.5, 90.2, 1.60, 4.3))))
PAPER_TABLE4_BY_RUN = {name: figures for _, name, figures in PAPER_TABLE4}
# Table 7, AP (%) per class: our class name -> (the paper's name, YOLOv8n, MCS-YOLOv8).
PAPER_TABLE7 = {'barnyard_grass': ('Barnyard grass', 84.2, 85.8), 'crabgrass': ('Crabgrass', 89.5, 89.1),
                'canada_thistle': ('Canada thistle', 76.3, 78.1), 'shepherds_purse': ("Shepherd's purse", 82.8, 82.5),
                'carolina_geranium': ('Carolina geranium', 80.1, 81.9),
                'roundleaf_toothcup': ('Roundleaf toothcup', 87.6, 88.2)}
TABLE7_RUNS = ('yolov8n', 'MCS')

# Table columns: header, record key, factor from our record to the paper's unit, decimals.
METRIC_COLUMNS = {'map50': ('mAP@0.5 (%)', 100, 1), 'map50_95': ('mAP@0.5:0.95 (%)', 100, 1),
                  'gflops_640': ('FLOPs (G) at 640', 1, 1), 'params': ('Params (M)', 1e-6, 2),
                  'file_size_mb': ('Size (MB)', 1, 1), 'precision': ('Precision (%)', 100, 1),
                  'recall': ('Recall (%)', 100, 1)}
TABLE3_COLUMNS = ('map50', 'map50_95', 'gflops_640', 'params', 'file_size_mb', 'precision', 'recall')
TABLE4_COLUMNS = ('map50', 'map50_95', 'precision', 'recall', 'params', 'gflops_640')
MISSING = '—'


def variant_options(base: TrainOptions, variant: Variant, output: Path) -> TrainOptions:
    """The shared recipe with this variant's model and loss, resuming whatever its folder holds."""
    return replace(base, model=variant.model, box_loss=variant.box_loss, output=str(output / variant.name),
                   resume=True)


def recipe_of(options: dict) -> dict:
    """The training options that change what a run learns (TrainOptions as a dict)."""
    return {k: v for k, v in options.items() if k not in RUN_ONLY_FIELDS}


def trained_epochs(options: TrainOptions) -> int:
    """Epochs already in OUTPUT/last.pt (0 if none).

    Refuses a folder trained with another recipe, so that one table never mixes budgets.
    """
    path = Path(options.output) / 'last.pt'
    if not path.is_file():
        return 0
    metadata = checkpoint.load(path)[1]
    wanted, found = recipe_of(asdict(options)), recipe_of(metadata['options'])
    if wanted != found:
        changes = ', '.join(f'{k} {found.get(k)!r} (now {v!r})' for k, v in wanted.items() if found.get(k) != v)
        raise ValueError(f'{path} was trained with another recipe: {changes}; use another --output or remove it')
    return metadata['epochs']


def train_variant(options: TrainOptions, done: int, position: str) -> None:
    """Train unless `done` (epochs already in its folder) is the whole budget; says which variant it is at."""
    if done >= options.epochs:
        print(f'{position}: finished checkpoint in {options.output} ({done} epochs), not trained again', flush=True)
        return
    resumed = f', resuming after epoch {done}' if done else ''
    print(f'{position}: training {options.epochs} epochs at {options.image_size} -> {options.output}{resumed}',
          flush=True)
    train(options)


def evaluate_variant(variant: Variant, folder: Path, dataset: YoloDataset, device: str) -> dict:
    """Every figure of one configuration.

    The best checkpoint's COCO metrics on `dataset`, its complexity and file size, and the whole run's
    training time.
    """
    weights = folder / 'best.pt'
    model, best = checkpoint.load(weights)
    config = model.config
    record = {'label': variant.label, 'variant': config.variant,
              'modules': ''.join(key for key, flag in ABLATION_FLAGS.items() if getattr(config, flag)),
              # The rule training used: the same class picks the loss from the same arguments.
              'box_loss': DetectionLoss(model, box=variant.box_loss).box_loss_name,
              'params': parameter_count(model), 'gflops_640': round(gflops(model, PAPER_IMAGE_SIZE), 3),
              'image_size': dataset.image_size, 'gflops_at_image_size': round(gflops(model, dataset.image_size), 3),
              'file_size_mb': round(weights.stat().st_size / 2 ** 20, 3)}
    metrics = validate(model.to(device), dataset, device=device, confidence=CONFIDENCE)
    record.update({k: metrics[k] for k in ('map50', 'map50_95', 'precision', 'recall')},
                  per_class=metrics['per_class'], best_epoch=best['epochs'],
                  # best.pt's time stops at its epoch; last.pt's is the whole run's.
                  train_seconds=checkpoint.load(folder / 'last.pt')[1]['train_seconds'], weights=str(weights))
    return record


def train_and_evaluate(base: TrainOptions, output: Path, chosen: list[Variant],
                       evaluate: Callable[[Variant, Path, YoloDataset], dict]) -> tuple[dict, dict]:
    """Train (or reuse) every chosen run with one recipe into OUTPUT/<name>/, then `evaluate` each.

    Each is evaluated on the val split; returns the records by name and the report fields every such table
    shares.
    """
    base = replace(base, data=str(Path(base.data).resolve()))  # one spelling, so a re-run matches its checkpoints
    started = time.monotonic()
    runs = [variant_options(base, variant, output) for variant in chosen]
    done = [trained_epochs(options) for options in runs]  # all checked first: a refusal comes before any training
    for index, (variant, options, epochs) in enumerate(zip(chosen, runs, done), 1):
        train_variant(options, epochs, f'[{index}/{len(chosen)}] {variant.name} ({variant.label})')
    torch.set_num_threads(base.threads)
    dataset = YoloDataset(base.data, 'val', base.image_size)
    records = {}
    for index, variant in enumerate(chosen, 1):
        print(f'[{index}/{len(chosen)}] evaluating {variant.name} on {len(dataset)} val images', flush=True)
        records[variant.name] = evaluate(variant, output / variant.name, dataset)
    shared = {'data': base.data, 'data_source': dataset.source, 'class_names': list(dataset.class_names),
              'train_images': len(YoloDataset(base.data, 'train', base.image_size)), 'val_images': len(dataset),
              'val_objects': sum(len(labels) for labels in dataset.labels),
              'budget': {k: v for k, v in recipe_of(asdict(base)).items() if k not in ('data', *VARIANT_FIELDS)},
              # This command's; a variant it resumed may have trained its first epochs with others.
              'run_settings': {k: getattr(base, k) for k in ('device', 'threads', 'workers')},
              'evaluation': {'split': 'val', 'protocol': 'COCO (pycocotools)', 'confidence': CONFIDENCE,
                             'weights': 'best.pt of each run (its best validation mAP@0.5:0.95 epoch)'},
              'command_seconds': round(time.monotonic() - started, 1)}  # this invocation's
    return records, shared


def run_ablation(base: TrainOptions, output: Path, names: list[str] | tuple[str, ...] = VARIANT_NAMES) -> dict:
    """Train (or reuse) and evaluate the named variants; returns the ablation.json content.

    Writes ablation.json, tables.md and ablation.png into `output` and prints the tables.
    """
    records, shared = train_and_evaluate(
        base, output, [v for v in VARIANTS if v.name in names],
        lambda variant, folder, dataset: evaluate_variant(variant, folder, dataset, base.device))
    report = {**shared, 'variants': records,
              'paper': {'table3': PAPER_TABLE3, 'table4': [{'loss': loss, 'variant': name, **figures}
                                                           for loss, name, figures in PAPER_TABLE4],
                        'table7': {name: dict(zip(('label', 'yolov8n', 'MCS'), row))
                                   for name, row in PAPER_TABLE7.items()}}}
    write_report(output, report, ('ablation.json', 'tables.md', 'ablation.png'), tables_markdown, save_ablation_plot)
    return report


def write_report(output: Path, report: dict, names: tuple[str, str, str], markdown: Callable[[dict], str],
                 plot: Callable[[dict, Path], None]) -> None:
    """Write `report` as JSON, its markdown tables and its plot into `output`, and print the tables.

    `names` are the three file names, in that order.
    """
    json_name, markdown_name, plot_name = names
    output.mkdir(parents=True, exist_ok=True)
    (output / json_name).write_text(json.dumps(report, indent=1))
    tables = markdown(report)
    (output / markdown_name).write_text(tables)
    plot(report, output / plot_name)
    print(tables)
    print(f'wrote {output / json_name}, {output / markdown_name} and {output / plot_name}')


def _ours(record: dict | None, key: str) -> float | None:
    """Our figure in the paper's unit, or None where the variant was not run."""
    return None if record is None else record[key] * METRIC_COLUMNS[key][1]


def _cell(ours: float | None, paper: float | None, digits: int) -> str:
    def text(value: float | None) -> str:
        return MISSING if value is None else f'{value:.{digits}f}'

    return f'{text(ours)} / {text(paper)}'


def _table(first_header: str, rows: list[tuple[str, dict | None, dict]], columns: tuple[str, ...],
           extra: dict[str, Callable[[dict], str]]) -> list[str]:
    """Markdown rows: a label, then 'ours / paper' per metric column, then our-only columns."""
    headers = [first_header, *(METRIC_COLUMNS[k][0] for k in columns), *extra]
    lines = ['| ' + ' | '.join(headers) + ' |', '| --- |' + ' ---: |' * (len(headers) - 1)]
    for label, record, paper in rows:
        cells = [_cell(_ours(record, k), paper.get(k), METRIC_COLUMNS[k][2]) for k in columns]
        cells += [MISSING if record is None else show(record) for show in extra.values()]
        lines.append('| ' + ' | '.join([label, *cells]) + ' |')
    return lines


def epochs_text(count: int) -> str:
    return f"{count} epoch{'s' * (count != 1)}"


def _budget_sentence(report: dict) -> str:
    b = report['budget']
    on_cpu = report['run_settings']['device'] == 'cpu'
    where = 'the CPU' if on_cpu else report['run_settings']['device']
    return (f"Each cell is ours / the paper's. Ours: {report['data_source'] or 'images'} from `{report['data']}`, "
            f"{report['train_images']} training and {report['val_images']} validation images "
            f"({report['val_objects']} validation objects); every configuration trained with the same recipe and "
            f"budget ({epochs_text(b['epochs'])} at {b['image_size']}x{b['image_size']}, "
            f"batch {b['batch']}, SGD lr0 {b['lr0']}, momentum {b['momentum']}, weight decay {b['weight_decay']}, "
            f"augmentations {'on' if b['augment'] else 'off'}, seed {b['seed']}, on {where}) and its best checkpoint "
            f'evaluated on the validation split (COCO protocol; precision and recall at confidence '
            f"{report['evaluation']['confidence']}): a small {'CPU ' * on_cpu}budget against the paper's field "
            f'photographs at 640x640 and 300 epochs, so compare orderings and ratios, not values.')


def tables_markdown(report: dict) -> str:
    """Tables 3, 4 and 7 as a markdown fragment, our figures beside the paper's."""
    runs = report['variants']
    size = report['budget']['image_size']
    labels = {v.name: v.label for v in VARIANTS}
    table3 = _table('Model', [(labels[name], runs.get(name), paper) for name, paper in PAPER_TABLE3.items()],
                    TABLE3_COLUMNS, {f'FLOPs (G) at {size}': lambda r: f"{r['gflops_at_image_size']:.2f}",
                                     'box loss': lambda r: r['box_loss'],
                                     'best epoch': lambda r: str(r['best_epoch']),
                                     'training (s)': lambda r: f"{r['train_seconds']:.0f}"})
    table4 = _table('Box loss (M + C structure)', [(loss, runs.get(name), paper) for loss, name, paper in PAPER_TABLE4],
                    TABLE4_COLUMNS, {'our run': lambda r: f"`{Path(r['weights']).parent.name}` ({r['box_loss']})"})
    yolo, mcs = (runs.get(name) for name in TABLE7_RUNS)
    classes = [*PAPER_TABLE7, *(n for n in report['class_names'] if n not in PAPER_TABLE7)]
    table7 = ['| Class | AP@0.5 (%) YOLOv8n | AP@0.5 (%) MCS-YOLOv8 |', '| --- | ---: | ---: |']
    for name in classes:
        paper_name, paper_yolo, paper_mcs = PAPER_TABLE7.get(name, (name, None, None))
        table7.append(f'| {paper_name} | {_cell(_class_ap(yolo, name), paper_yolo, 1)} | '
                      f'{_cell(_class_ap(mcs, name), paper_mcs, 1)} |')
    paper_mc, paper_ciou = PAPER_TABLE3['MC']['map50'], PAPER_TABLE4_BY_RUN['MC']['map50']
    return '\n'.join([
        '### Ablation (`weed-detector ablation`) beside the paper', '', _budget_sentence(report), '',
        '**Table 3.** Ablation: M = MobileNetV3 backbone, C = CBAM in the neck, S = Shape-IoU loss. FLOPs are 2 x '
        'MACs (torch FlopCounterMode); size is the checkpoint file (fp16 weights).', '', *table3, '',
        '**Table 4.** Box losses on the M + C structure. CIoU is the loss of every configuration without S '
        f"(YOLOv8's), so its row is Table 3's M + C run and Shape-IoU's is M + C + S (the paper's own M + C "
        f'mAP@0.5 differs between its Tables 3 and 4: {paper_mc} and {paper_ciou}).', '', *table4, '',
        '**Table 7.** Per-class AP@0.5, YOLOv8n and MCS-YOLOv8 (M + C + S).', '', *table7, ''])


def _class_ap(record: dict | None, name: str) -> float | None:
    if record is None or name not in record['per_class']:
        return None
    return record['per_class'][name]['ap50'] * 100


def _paper_maps(name: str) -> tuple[float, float]:
    """The paper's mAP@0.5 and mAP@0.5:0.95 of a variant: Table 3's row, else Table 4's."""
    figures = PAPER_TABLE3.get(name) or PAPER_TABLE4_BY_RUN[name]
    return figures['map50'], figures['map50_95']


def save_ablation_plot(report: dict, path: Path) -> Path:
    """Left: mAP per variant, ours and the paper's. Right: Table 7's per-class AP@0.5."""
    names = [v.name for v in VARIANTS]
    labels = [v.label.replace(', ', '\n') for v in VARIANTS]
    runs = report['variants']
    figure, (left, right) = plt.subplots(1, 2, figsize=(14, 5), dpi=110, gridspec_kw={'width_ratios': [3, 2]})
    positions = np.arange(len(names))
    series = [('ours mAP@0.5', [_ours(runs.get(n), 'map50') for n in names], '#2e7d32'),
              ('paper mAP@0.5', [_paper_maps(n)[0] for n in names], '#a5d6a7'),
              ('ours mAP@0.5:0.95', [_ours(runs.get(n), 'map50_95') for n in names], '#1565c0'),
              ('paper mAP@0.5:0.95', [_paper_maps(n)[1] for n in names], '#90caf9')]
    _bars(left, positions, series)
    left.set_xticks(positions, labels, fontsize=8)
    left.set(ylabel='%', title='Tables 3 and 4: mAP per configuration (missing bar: not run)')
    classes = list(PAPER_TABLE7)
    yolo, mcs = (runs.get(name) for name in TABLE7_RUNS)
    series = [('YOLOv8n, ours', [_class_ap(yolo, c) for c in classes], '#ef6c00'),
              ('YOLOv8n, paper', [PAPER_TABLE7[c][1] for c in classes], '#ffcc80'),
              ('MCS-YOLOv8, ours', [_class_ap(mcs, c) for c in classes], '#6a1b9a'),
              ('MCS-YOLOv8, paper', [PAPER_TABLE7[c][2] for c in classes], '#ce93d8')]
    positions = np.arange(len(classes))
    _bars(right, positions, series)
    right.set_xticks(positions, [PAPER_TABLE7[c][0].replace(' ', '\n', 1) for c in classes], fontsize=8)
    right.set(ylabel='AP@0.5 (%)', title='Table 7: per-class AP@0.5')
    b = report['budget']
    figure.suptitle(f"ours: {Path(report['data']).parent}, {epochs_text(b['epochs'])} at {b['image_size']}, "
                    f"batch {b['batch']}; paper: its photographs, 300 epochs at 640", fontsize=10)
    figure.tight_layout()
    figure.savefig(path)
    plt.close(figure)
    return path


def _bars(axes, positions: np.ndarray, series: list[tuple[str, list[float | None], str]]) -> None:
    """Grouped bars, one group per position, each value written on its bar.

    So a zero reads apart from a missing bar; a None value leaves its bar out.
    """
    width = 0.8 / len(series)
    for index, (label, values, colour) in enumerate(series):
        heights = [np.nan if v is None else v for v in values]
        bars = axes.bar(positions + (index - (len(series) - 1) / 2) * width, heights, width, label=label, color=colour)
        axes.bar_label(bars, ['' if v is None else f'{v:.0f}' for v in values], fontsize=6)
    axes.set_ylim(0, 118)  # room for the legend above the bars
    axes.grid(axis='y', alpha=0.3)
    axes.legend(fontsize=7, loc='upper center', ncol=2)

"""Training and validation loops: the paper's recipe as defaults (SGD, lr 0.01, momentum
0.92, weight decay 5e-4, 640x640, batch 32, 300 epochs) with YOLOv8's warm-up, linear
learning-rate decay and an exponential moving average of the weights (EMA)."""
from __future__ import annotations

import copy
import json
import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import torch
from torch import nn
from tqdm import tqdm

from weed_detector import checkpoint
from weed_detector.data import Augmentations, YoloDataset, collate
from weed_detector.evaluate import coco_metrics
from weed_detector.inference import non_max_suppression
from weed_detector.loss import DetectionLoss
from weed_detector.models import Detector, ablation_config

MODEL_MODULES = {'yolov8n': '', 'mcs-yolov8': 'MCS'}


@dataclass
class TrainOptions:
    data: str
    model: str = 'mcs-yolov8'        # yolov8n | mcs-yolov8 | any of M, C, S (ablation on YOLOv8n)
    image_size: int = 640
    epochs: int = 300
    batch: int = 32
    lr0: float = 0.01
    lrf: float = 0.01                # final learning rate, as a fraction of lr0
    momentum: float = 0.92
    weight_decay: float = 5e-4
    warmup_epochs: float = 3.0
    box_loss: str | None = None      # default: shape_iou with S, ciou otherwise
    augment: bool = True
    workers: int = 2
    device: str = 'cpu'
    threads: int = 2
    output: str = 'runs/train'
    seed: int = 0
    resume: bool = False
    val_interval: int = 1            # validate (and checkpoint) every this many epochs, and after the last


class ModelEMA:
    """Exponential moving average of the weights, its decay ramping up over the first updates."""

    def __init__(self, model: nn.Module, decay: float = 0.9999, ramp: float = 2000.0) -> None:
        self.model = copy.deepcopy(model).eval().requires_grad_(False)
        self.decay, self.ramp, self.updates = decay, ramp, 0

    @torch.no_grad()
    def update(self, model: nn.Module) -> None:
        self.updates += 1
        d = self.decay * (1 - math.exp(-self.updates / self.ramp))
        source = model.state_dict()
        for name, value in self.model.state_dict().items():
            if value.dtype.is_floating_point:
                value.mul_(d).add_(source[name].detach(), alpha=1 - d)


def _optimizer(model: nn.Module, options: TrainOptions) -> torch.optim.SGD:
    """Weight decay on conv/linear weights only, not on BatchNorm parameters or biases."""
    decay, no_decay = [], []
    for module in model.modules():
        for name, parameter in module.named_parameters(recurse=False):
            if not parameter.requires_grad:
                continue
            (no_decay if name == 'bias' or isinstance(module, nn.BatchNorm2d) else decay).append(parameter)
    return torch.optim.SGD([{'params': decay, 'weight_decay': options.weight_decay},
                            {'params': no_decay, 'weight_decay': 0.0}],
                           lr=options.lr0, momentum=options.momentum, nesterov=True)


def model_config(options: TrainOptions, class_names: tuple[str, ...]):
    modules = MODEL_MODULES.get(options.model, options.model)
    return ablation_config(modules, class_names, options.image_size)


@torch.no_grad()
def validate(model: Detector, dataset: YoloDataset, *, batch: int = 8, confidence: float = 0.001,
             iou: float = 0.6, device: str = 'cpu') -> dict:
    """COCO metrics of `model` on `dataset` (boxes in the letterboxed input frame)."""
    model.eval()
    loader = torch.utils.data.DataLoader(dataset, batch_size=batch, shuffle=False, collate_fn=collate)
    predictions, targets = [], []
    for images, rows in loader:
        decoded = model(images.to(device)).cpu()
        for i in range(len(images)):
            predictions.append(non_max_suppression(decoded[i], confidence, iou))
            targets.append(rows[rows[:, 0] == i, 1:])
    size = dataset.image_size
    return coco_metrics(predictions, targets, dataset.class_names, [(size, size)] * len(predictions))


def train(options: TrainOptions) -> dict:
    """Train, validating the EMA weights after every epoch; returns the best epoch's metrics."""
    torch.manual_seed(options.seed)
    torch.set_num_threads(options.threads)
    output = Path(options.output)
    output.mkdir(parents=True, exist_ok=True)
    augment = Augmentations() if options.augment else None
    train_set = YoloDataset(options.data, 'train', options.image_size, augment, seed=options.seed)
    val_set = YoloDataset(options.data, 'val', options.image_size)
    model = Detector(model_config(options, train_set.class_names)).to(options.device)
    criterion = DetectionLoss(model, box=options.box_loss)
    optimizer = _optimizer(model, options)
    ema = ModelEMA(model)
    start_epoch, best = 0, {'map50_95': -1.0}
    state_path = output / 'last_state.pt'
    if options.resume and state_path.is_file():
        state = torch.load(state_path, map_location=options.device, weights_only=False)
        model.load_state_dict(state['model'])
        ema.model.load_state_dict(state['ema'])
        ema.updates = state['ema_updates']
        optimizer.load_state_dict(state['optimizer'])
        start_epoch, best = state['epoch'] + 1, state['best']
    loader = torch.utils.data.DataLoader(train_set, batch_size=options.batch, shuffle=True, collate_fn=collate,
                                         num_workers=options.workers, drop_last=len(train_set) > options.batch,
                                         persistent_workers=options.workers > 0)
    batches = len(loader)
    warmup_iterations = max(round(options.warmup_epochs * batches), 1) if options.warmup_epochs > 0 else 0
    schedule = lambda epoch: (1 - epoch / options.epochs) * (1.0 - options.lrf) + options.lrf  # noqa: E731
    history = []
    started = time.monotonic()
    for epoch in range(start_epoch, options.epochs):
        model.train()
        progress = tqdm(loader, desc=f'epoch {epoch + 1}/{options.epochs}', unit='batch', leave=False)
        totals = {'box': 0.0, 'cls': 0.0, 'dfl': 0.0}
        for step, (images, targets) in enumerate(progress):
            iteration = step + batches * epoch
            target_lr = options.lr0 * schedule(epoch)
            for index, group in enumerate(optimizer.param_groups):
                if iteration < warmup_iterations:  # linear warm-up; the no-decay group starts high, as YOLOv8's biases
                    fraction = iteration / warmup_iterations
                    start = 0.1 if index == 1 else 0.0
                    group['lr'] = start + (target_lr - start) * fraction
                    group['momentum'] = 0.8 + (options.momentum - 0.8) * fraction
                else:
                    group['lr'] = target_lr
                    group['momentum'] = options.momentum
            loss, parts = criterion(model(images.to(options.device)), targets.to(options.device))
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            torch.nn.utils.clip_grad_norm_(model.parameters(), 10.0)
            optimizer.step()
            ema.update(model)
            for key in totals:
                totals[key] += parts[key]
            progress.set_postfix({k: f'{v / (step + 1):.3f}' for k, v in totals.items()})
        if (epoch + 1) % options.val_interval and epoch + 1 != options.epochs:
            continue
        metrics = validate(ema.model, val_set, device=options.device)
        record = {'epoch': epoch + 1, **{f'loss_{k}': v / max(batches, 1) for k, v in totals.items()},
                  'map50': metrics['map50'], 'map50_95': metrics['map50_95'],
                  'precision': metrics['precision'], 'recall': metrics['recall']}
        history.append(record)
        tqdm.write(json.dumps(record))
        metadata = {'trained_on': str(options.data), 'epochs': epoch + 1, 'options': asdict(options),
                    'val': {k: metrics[k] for k in ('map50', 'map50_95', 'precision', 'recall', 'per_class')},
                    'train_seconds': round(time.monotonic() - started, 1)}
        checkpoint.save(ema.model, output / 'last.pt', **metadata)
        if metrics['map50_95'] > best['map50_95']:
            best = {**record, 'per_class': metrics['per_class']}
            checkpoint.save(ema.model, output / 'best.pt', **metadata)
        torch.save({'model': model.state_dict(), 'ema': ema.model.state_dict(), 'ema_updates': ema.updates,
                    'optimizer': optimizer.state_dict(), 'epoch': epoch, 'best': best}, state_path)
    (output / 'history.json').write_text(json.dumps(history, indent=1))
    return best

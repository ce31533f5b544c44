"""Training: the paper's recipe as defaults, with YOLOv8's warm-up, decay and weight averaging.

The recipe: SGD, lr 0.01, momentum 0.92, weight decay 5e-4, 640x640, batch 32, 300 epochs; YOLOv8's
warm-up, linear learning-rate decay and an exponential moving average of the weights (EMA).
"""
from __future__ import annotations

import copy
from dataclasses import asdict, dataclass
import json
import math
import os
from pathlib import Path
import time

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from weed_detector import checkpoint
from weed_detector.data import Augmentations, collate, YoloDataset
from weed_detector.evaluate import validate
from weed_detector.loss import DetectionLoss
from weed_detector.models import ablation_config, BaselineConfig, BaselineDetector, BASELINES, Detector

MODEL_MODULES = {'yolov8n': '', 'mcs-yolov8': 'MCS'}


@dataclass
class TrainOptions:
    data: str
    model: str = 'mcs-yolov8'        # yolov8n | mcs-yolov8 | any of M, C, S (ablation on YOLOv8n) | a baseline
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
    init: str = ''                   # start from this checkpoint's weights where the shapes match (fine-tuning)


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


def build_model(options: TrainOptions, class_names: tuple[str, ...], keypoints: int = 0) -> Detector | BaselineDetector:
    """The untrained model `options.model` names.

    One of ours (with the base keypoint head when the data labels it) or a torchvision baseline (Table 5,
    boxes only).
    """
    if options.model in BASELINES:
        return BaselineDetector(BaselineConfig(options.model, class_names, options.image_size))
    modules = MODEL_MODULES.get(options.model, options.model)
    return Detector(ablation_config(modules, class_names, options.image_size, keypoints))


def initialise_from(model: nn.Module, path: str) -> list[str]:
    """Copy a checkpoint's weights into `model` wherever name and shape match; the names copied.

    How a detector trained on other classes (or without the keypoint head) starts a new training:
    the backbone, neck and box branch carry over, a class layer of another size starts afresh.
    """
    source, _ = checkpoint.load(path)
    own = model.state_dict()
    matching = {name: value for name, value in source.state_dict().items()
                if name in own and own[name].shape == value.shape}
    model.load_state_dict({**own, **matching})
    return sorted(matching)


@dataclass(frozen=True)
class Distributed:
    """This process's place in a torchrun job (rank 0 of 1 when started without torchrun)."""

    rank: int = 0
    local_rank: int = 0
    world_size: int = 1

    @classmethod
    def from_environment(cls) -> Distributed:
        return cls(int(os.environ.get('RANK', 0)), int(os.environ.get('LOCAL_RANK', 0)),
                   int(os.environ.get('WORLD_SIZE', 1)))

    @property
    def main(self) -> bool:
        return self.rank == 0


def _seed_worker(worker_id: int) -> None:
    """Each data-loader worker (and each rank) draws its own augmentations, not copies of one stream."""
    info = torch.utils.data.get_worker_info()
    info.dataset.rng = np.random.default_rng(torch.initial_seed() % 2 ** 32)


def train(options: TrainOptions) -> dict:
    """Train, validating the EMA weights every `val_interval` epochs; returns the best epoch's metrics.

    Under torchrun each process trains on its share of every batch (`batch` is the total
    over all processes) with DistributedDataParallel: NCCL on CUDA, one GPU per process
    (LOCAL_RANK), gloo on the CPU. Only rank 0 validates, writes checkpoints and shows progress.
    """
    job = Distributed.from_environment()
    device = options.device
    if job.world_size > 1:
        if options.batch % job.world_size:
            raise ValueError(f'batch {options.batch} does not split evenly over {job.world_size} processes')
        if device.startswith('cuda'):
            device = f'cuda:{job.local_rank}'
            torch.cuda.set_device(device)
        torch.distributed.init_process_group('nccl' if device.startswith('cuda') else 'gloo')
    try:
        return Trainer(options, job, device).fit()
    finally:
        if job.world_size > 1:
            torch.distributed.destroy_process_group()


class Trainer:
    """One training run in this process: model, EMA, optimiser, data, and the best epoch so far."""

    def __init__(self, options: TrainOptions, job: Distributed, device: str) -> None:
        self.options, self.job, self.device = options, job, device
        torch.manual_seed(options.seed)
        torch.set_num_threads(options.threads)
        self.output = Path(options.output)
        self.output.mkdir(parents=True, exist_ok=True)
        augment = Augmentations() if options.augment else None
        self.train_set = YoloDataset(options.data, 'train', options.image_size, augment, seed=options.seed + job.rank)
        self.val_set = YoloDataset(options.data, 'val', options.image_size)
        self.model = build_model(options, self.train_set.class_names, self.train_set.keypoints).to(device)
        if options.init and not options.resume:
            copied = initialise_from(self.model, options.init)
            if job.main:
                tqdm.write(f'started from {options.init}: {len(copied)} of {len(self.model.state_dict())} tensors')
        # torchvision's detectors compute their own losses in their forward pass.
        self.criterion = None if isinstance(self.model, BaselineDetector) else DetectionLoss(self.model,
                                                                                             box=options.box_loss)
        self.optimizer = _optimizer(self.model, options)
        self.ema = ModelEMA(self.model)
        self.start_epoch, self.best, self.previous_seconds = 0, {'map50_95': -1.0}, 0.0
        self.history: list[dict] = []
        state_path = self.output / 'last_state.pt'
        if options.resume and state_path.is_file():
            state = torch.load(state_path, map_location=device, weights_only=False)
            self.model.load_state_dict(state['model'])
            self.ema.model.load_state_dict(state['ema'])
            self.ema.updates = state['ema_updates']
            self.optimizer.load_state_dict(state['optimizer'])
            self.start_epoch, self.best = state['epoch'] + 1, state['best']
            self.previous_seconds = state.get('train_seconds', 0.0)
        self.forward: nn.Module = self.model
        self.sampler = None
        if job.world_size > 1:
            self.forward = torch.nn.parallel.DistributedDataParallel(
                self.model, device_ids=[job.local_rank] if device.startswith('cuda') else None)
            self.sampler = torch.utils.data.distributed.DistributedSampler(
                self.train_set, job.world_size, job.rank, shuffle=True, seed=options.seed)
        self.loader = torch.utils.data.DataLoader(
            self.train_set, batch_size=options.batch // job.world_size, shuffle=self.sampler is None,
            sampler=self.sampler, collate_fn=collate, num_workers=options.workers,
            drop_last=len(self.train_set) > options.batch, worker_init_fn=_seed_worker,
            persistent_workers=options.workers > 0, generator=torch.Generator().manual_seed(options.seed + job.rank))

    def fit(self) -> dict:
        options, batches = self.options, len(self.loader)
        started = time.monotonic()
        for epoch in range(self.start_epoch, options.epochs):
            self.model.train()
            if self.sampler is not None:
                self.sampler.set_epoch(epoch)
            progress = tqdm(self.loader, desc=f'epoch {epoch + 1}/{options.epochs}', unit='batch', leave=False,
                            disable=not self.job.main)
            totals: dict[str, float] = {}
            for step, (images, targets) in enumerate(progress):
                iteration = step + batches * epoch
                self._set_learning_rate(iteration, epoch, batches)
                loss, parts = self._loss(images.to(self.device), targets.to(self.device))
                self.optimizer.zero_grad(set_to_none=True)
                # DDP averages gradients over processes; the loss scales with the batch, so this
                # restores the gradient one process would get from the whole batch.
                (loss * self.job.world_size).backward()
                torch.nn.utils.clip_grad_norm_(self.model.parameters(), 10.0)
                self.optimizer.step()
                self.ema.update(self.model)
                for key, value in parts.items():
                    totals[key] = totals.get(key, 0.0) + value
                per_step = (time.monotonic() - started) / (iteration + 1 - batches * self.start_epoch)
                progress.set_postfix({**{k: f'{v / (step + 1):.3f}' for k, v in totals.items()},
                                      'run_eta': _duration(per_step * (batches * options.epochs - iteration - 1))})
            if (epoch + 1) % options.val_interval and epoch + 1 != options.epochs:
                continue
            if self.job.main:
                losses = {f'loss_{k}': v / max(batches, 1) for k, v in totals.items()}
                self._validate_and_save(epoch, losses, self.previous_seconds + time.monotonic() - started)
            if self.job.world_size > 1:
                torch.distributed.barrier()
        if self.job.main:
            (self.output / 'history.json').write_text(json.dumps(self.history, indent=1))
        return self.best

    def _loss(self, images: torch.Tensor, targets: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
        """One batch's loss and its named parts (ours: box, cls, dfl; a baseline's: torchvision's)."""
        if self.criterion is None:
            losses = self.forward(images, targets)
            return sum(losses.values()), {name.removeprefix('loss_'): value.item() for name, value in losses.items()}
        return self.criterion(self.forward(images), targets)

    def _set_learning_rate(self, iteration: int, epoch: int, batches: int) -> None:
        """Linear warm-up (the no-decay group, YOLOv8's biases, starts high), then linear decay per epoch."""
        options = self.options
        warmup = max(round(options.warmup_epochs * batches), 1) if options.warmup_epochs > 0 else 0
        target = options.lr0 * ((1 - epoch / options.epochs) * (1.0 - options.lrf) + options.lrf)
        for index, group in enumerate(self.optimizer.param_groups):
            if iteration < warmup:
                fraction = iteration / warmup
                start = 0.1 if index == 1 else 0.0
                group['lr'] = start + (target - start) * fraction
                group['momentum'] = 0.8 + (options.momentum - 0.8) * fraction
            else:
                group['lr'] = target
                group['momentum'] = options.momentum

    def _validate_and_save(self, epoch: int, losses: dict, train_seconds: float) -> None:
        """Validate the EMA weights; write the history, last/best checkpoints and the resume state."""
        metrics = validate(self.ema.model, self.val_set, device=self.device)
        record = {'epoch': epoch + 1, **losses, **{k: metrics[k] for k in ('map50', 'map50_95', 'precision', 'recall')}}
        if 'keypoints' in metrics:
            record.update(kpt_ap=metrics['keypoints']['kpt_ap'], kpt_median_px=metrics['keypoints']['median_px'])
        self.history.append(record)
        tqdm.write(json.dumps(record))
        metadata = {'trained_on': str(self.options.data), 'data_source': self.train_set.source,
                    'scene_seeds': self.train_set.spec.get('scene_seeds'),
                    'epochs': epoch + 1, 'options': asdict(self.options),
                    'train_images': len(self.train_set), 'val_images': len(self.val_set),
                    'processes': self.job.world_size, 'train_seconds': round(train_seconds, 1),
                    'val': {k: metrics[k] for k in ('map50', 'map50_95', 'precision', 'recall', 'per_class',
                                                    'keypoints') if k in metrics}}
        checkpoint.save(self.ema.model, self.output / 'last.pt', **metadata)
        if metrics['map50_95'] > self.best['map50_95']:
            self.best = {**record, 'per_class': metrics['per_class']}
            checkpoint.save(self.ema.model, self.output / 'best.pt', **metadata)
        torch.save({'model': self.model.state_dict(), 'ema': self.ema.model.state_dict(),
                    'ema_updates': self.ema.updates, 'optimizer': self.optimizer.state_dict(), 'epoch': epoch,
                    'best': self.best, 'train_seconds': train_seconds}, self.output / 'last_state.pt')


def _duration(seconds: float) -> str:
    minutes, seconds = divmod(int(seconds), 60)
    return f'{minutes // 60}:{minutes % 60:02d}:{seconds:02d}'

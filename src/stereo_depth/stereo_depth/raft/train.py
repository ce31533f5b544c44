r"""`raft-stereo-train`: train or fine-tune RAFT-Stereo on a simulator stereo export (official recipe).

    raft-stereo-train --data /tmp/sim_stereo --preset realtime --output raft.pt \
        --batch_size 2 --image_size 192 320 --num_steps 2000 --train_iters 7 --spatial_scale -0.2 0.4
    ... --resume                      continue from raft.pt.resume (written with every checkpoint);
                                      a changed --num_steps re-plans the rest of the schedule
    ... --restore_ckpt raftstereo-realtime.pth     fine-tune official (or our) weights

Recipe as the official train_stereo.py: sequence loss over every iteration's upsampled
prediction (L1 over valid pixels, gamma 0.9), AdamW, one-cycle learning rate (linear,
pct_start 0.01, over num_steps + 100 as official), gradient norm clipped to 1.0, BatchNorm
kept frozen, random crops with colour jitter (asymmetric chance 0.2), eraser and optional
spatial scaling. Data: DATA/train of `weed_sim sim stereo` (stereo_data.simulator).

Writes --output every --checkpoint_every steps and at the end, in our fp16 format
(checkpoint.save; metadata: data, steps, time, options, final loss, and the DATA/val EPE
and bad-2 after the last step), plus OUTPUT.resume with the fp32 weights and optimiser state.
"""
from __future__ import annotations

import argparse
from collections.abc import Sequence
import math
from pathlib import Path
import platform
import sys
import time

import numpy as np
import torch
from torch import nn
from tqdm import tqdm

from .augment import Jitter, StereoAugmentor
from .checkpoint import load, save
from .config import preset
from .estimator import RAFTStereoEstimator
from .model import build, RAFTStereo
from ..metrics import disparity_metrics, mean_metrics
from ..stereo_data import simulator, StereoSample

RESUME_FORMAT = 'weedbot-raft-stereo-train/1'
MAX_DISPARITY_PX = 700.0  # official max_flow: larger ground truth is treated as invalid


def sequence_loss(predictions: Sequence[torch.Tensor], truth: torch.Tensor, valid: torch.Tensor,
                  gamma: float = 0.9) -> torch.Tensor:
    """Exponentially weighted L1 of every iteration's prediction, as official RAFT-Stereo.

    predictions: N tensors Bx1xHxW (first to last iteration); truth Bx1xHxW px (finite everywhere);
    valid Bx1xHxW bool. Prediction i of N weighs g**(N - 1 - i) with g = gamma**(15 / (N - 1)):
    the last weighs 1 and the first gamma**15 (0.21 for 0.9) whatever N, so N = 16 uses gamma
    itself. The weights are not normalised to sum 1 (as official): the loss is about 5 x the
    final L1 at N = 16. Each term is the mean absolute error over the valid pixels of the batch.
    """
    count = len(predictions)
    if count == 0:
        raise ValueError('sequence_loss needs at least one prediction')
    if not bool(valid.any()):
        raise ValueError('no valid ground-truth pixel in the batch')
    adjusted = gamma ** (15 / (count - 1)) if count > 1 else 1.0
    return sum(adjusted ** (count - 1 - i) * (prediction - truth).abs()[valid].mean()
               for i, prediction in enumerate(predictions))


def initialise(model: RAFTStereo) -> RAFTStereo:
    """The official encoder initialisation for a model trained from scratch (Kaiming, fan-out; norms 1/0)."""
    encoders = [model.cnet, getattr(model, 'fnet', None), getattr(model, 'conv2', None)]
    for module in (m for encoder in encoders if encoder is not None for m in encoder.modules()):
        if isinstance(module, nn.Conv2d):
            nn.init.kaiming_normal_(module.weight, mode='fan_out', nonlinearity='relu')
        elif isinstance(module, (nn.BatchNorm2d, nn.InstanceNorm2d, nn.GroupNorm)) and module.weight is not None:
            nn.init.constant_(module.weight, 1.0)
            nn.init.constant_(module.bias, 0.0)
    return model


def freeze_batch_norm(model: nn.Module) -> None:
    """Put the BatchNorm layers in eval mode (running statistics fixed), as official.

    Batches of 2-8 crops are too small for batch statistics.
    """
    for module in model.modules():
        if isinstance(module, nn.BatchNorm2d):
            module.eval()


def make_batch(samples: Sequence[StereoSample], augment: StereoAugmentor, rng: np.random.Generator,
               batch_size: int, device: torch.device) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Left, right (Bx3xHxW float 0..255), truth (Bx1xHxW px, 0 where unknown) and valid (Bx1xHxW bool)."""
    lefts, rights, truths = [], [], []
    for index in rng.integers(0, len(samples), size=batch_size):
        sample = samples[int(index)]
        left, right, truth = augment(_rgb(sample.left), _rgb(sample.right), sample.disparity, rng)
        lefts.append(left)
        rights.append(right)
        truths.append(truth)
    images = [torch.from_numpy(np.stack(views)).permute(0, 3, 1, 2).float().to(device) for views in (lefts, rights)]
    truth = torch.from_numpy(np.stack(truths))[:, None].to(device)
    valid = torch.isfinite(truth) & (truth > 0) & (truth < MAX_DISPARITY_PX)
    # Unknown pixels must hold a finite value: NaN would poison the gradient even where masked out.
    return images[0], images[1], torch.where(valid, truth, torch.zeros_like(truth)), valid


def _rgb(image: np.ndarray) -> np.ndarray:
    return np.repeat(image[..., None], 3, axis=2) if image.ndim == 2 else image


def validate(model: RAFTStereo, samples: Sequence[StereoSample], iters: int, device: str) -> dict[str, float]:
    """Scene-mean EPE (px), bad-1/2/3, D1 and density (fractions) of `model` on `samples` (metrics.py)."""
    estimate = RAFTStereoEstimator(model, iters=iters, device=device)
    rows = [disparity_metrics(estimate(s.left, s.right), s.disparity, s.mask).as_dict() for s in samples]
    result = mean_metrics(rows)
    result['frames'] = len(rows)
    return result


def parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(prog='raft-stereo-train', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--data', type=Path, required=True, help='weed_sim stereo export (DATA/train, DATA/val)')
    p.add_argument('--output', type=Path, default=Path('raft_stereo_sim.pt'), help='checkpoint to write')
    p.add_argument('--preset', choices=['realtime', 'middlebury'], default='realtime', help='architecture')
    p.add_argument('--restore_ckpt', type=Path, help='start from these weights (official .pth or ours)')
    p.add_argument('--resume', action='store_true', help='continue the run saved in OUTPUT.resume')
    p.add_argument('--batch_size', type=int, default=6, help='crops per step (official 6)')
    p.add_argument('--image_size', type=int, nargs=2, default=[320, 640], metavar=('H', 'W'),
                   help='crop size, multiples of 32 (official 320 720; 640 fits the half-scale simulator frames)')
    p.add_argument('--num_steps', type=int, default=100000, help='optimiser steps (official 100000)')
    p.add_argument('--lr', type=float, default=0.0002, help='peak learning rate of the one-cycle schedule')
    p.add_argument('--wdecay', type=float, default=0.00001, help='AdamW weight decay')
    p.add_argument('--train_iters', type=int, default=16, help='update iterations per training step (official 16)')
    p.add_argument('--valid_iters', type=int, help="iterations for the final validation (default: the preset's)")
    p.add_argument('--spatial_scale', type=float, nargs=2, default=[0.0, 0.0], metavar=('MIN', 'MAX'),
                   help='log2 zoom range of the spatial augmentation (official default 0 0 = off)')
    p.add_argument('--saturation_range', type=float, nargs=2, default=[0.6, 1.4], metavar=('MIN', 'MAX'))
    p.add_argument('--gamma', type=float, default=0.9, help='sequence-loss decay')
    p.add_argument('--clip', type=float, default=1.0, help='gradient norm clip')
    p.add_argument('--checkpoint_every', type=int, default=500, help='steps between checkpoints')
    p.add_argument('--val_frames', type=int, default=0, help='validation frames from DATA/val (0 = all, -1 = none)')
    p.add_argument('--seed', type=int, default=1234)
    p.add_argument('--device', default='cpu', help='torch device (cpu, cuda, cuda:1, ...)')
    p.add_argument('--threads', type=int, help='torch CPU threads')
    return p


def _check(args: argparse.Namespace) -> None:
    height, width = args.image_size
    if height % 32 or width % 32 or height < 64 or width < 64:
        raise ValueError(f'--image_size {height} {width}: both must be multiples of 32, at least 64')
    for name in ('batch_size', 'num_steps', 'train_iters', 'checkpoint_every'):
        if getattr(args, name) < 1:
            raise ValueError(f'--{name} must be at least 1, got {getattr(args, name)}')
    if not (0 < args.gamma <= 1):
        raise ValueError(f'--gamma must be in (0, 1], got {args.gamma}')


def _options(args: argparse.Namespace) -> dict:
    return {k: (str(v) if isinstance(v, Path) else v) for k, v in vars(args).items()}


def _one_cycle(optimizer: torch.optim.Optimizer, lr: float, num_steps: int,
               done: int = 0) -> torch.optim.lr_scheduler.OneCycleLR:
    """The official schedule: 1 % linear warm-up to `lr`, linear decay over num_steps + 100; `done` steps in."""
    return torch.optim.lr_scheduler.OneCycleLR(optimizer, lr, total_steps=num_steps + 100, pct_start=0.01,
                                               cycle_momentum=False, anneal_strategy='linear', last_epoch=done - 1)


def _hardware(device: torch.device) -> str:
    if device.type == 'cuda':
        return torch.cuda.get_device_name(device)
    return f'{platform.processor() or platform.machine()} CPU, {torch.get_num_threads()} torch threads'


def train(args: argparse.Namespace) -> dict:
    """Run the training `args` describe; the metadata written with the final checkpoint."""
    _check(args)
    if args.threads:
        torch.set_num_threads(args.threads)
    device = torch.device(args.device)
    samples = list(simulator(args.data, 'train'))
    heights_widths = sorted({s.disparity.shape for s in samples})
    resume_path = args.output.with_name(args.output.name + '.resume')

    if args.restore_ckpt:
        model, _ = load(args.restore_ckpt, args.preset)
    else:
        torch.manual_seed(args.seed)
        model = initialise(build(preset(args.preset)))
    model = model.to(device)
    optimizer = torch.optim.AdamW(model.parameters(), lr=args.lr, weight_decay=args.wdecay, eps=1e-8)
    scheduler = _one_cycle(optimizer, args.lr, args.num_steps)
    step, elapsed = 0, 0.0
    if args.resume:
        if not resume_path.is_file():
            raise ValueError(f'--resume: no training state at {resume_path}')
        state = torch.load(resume_path, map_location=device, weights_only=True)
        if state.get('format') != RESUME_FORMAT:
            raise ValueError(f'{resume_path} is not a {RESUME_FORMAT} training state')
        model.load_state_dict(state['model'])
        optimizer.load_state_dict(state['optimizer'])
        scheduler.load_state_dict(state['scheduler'])
        step, elapsed = state['step'], state['elapsed_s']
        if scheduler.total_steps != args.num_steps + 100:
            # A changed --num_steps re-plans the rest of the one-cycle schedule from the current step.
            scheduler = _one_cycle(optimizer, args.lr, args.num_steps, done=step)

    augment = StereoAugmentor(tuple(args.image_size), tuple(args.spatial_scale),
                              jitter=Jitter(saturation=tuple(args.saturation_range)))
    metadata = {'data': {'path': str(args.data), 'split': 'train', 'frames': len(samples),
                         'resolutions_hw': [list(s) for s in heights_widths]},
                'preset': args.preset, 'options': _options(args), 'hardware': _hardware(device)}

    def checkpoint(loss: float, epe: float) -> None:
        save(model, args.output, **metadata, steps=step, train_time_s=round(elapsed, 1),
             final_loss=loss, final_epe_px=epe)
        torch.save({'format': RESUME_FORMAT, 'model': model.state_dict(), 'optimizer': optimizer.state_dict(),
                    'scheduler': scheduler.state_dict(), 'step': step, 'elapsed_s': elapsed}, resume_path)

    model.train()
    freeze_batch_norm(model)
    loss_value = epe_value = math.nan
    bar = tqdm(total=args.num_steps, initial=step, desc='train', unit='step', dynamic_ncols=True)
    while step < args.num_steps:
        started = time.perf_counter()
        # One generator per step: a resumed run draws exactly the crops the uninterrupted one would.
        rng = np.random.default_rng([args.seed, step])
        left, right, truth, valid = make_batch(samples, augment, rng, args.batch_size, device)
        predictions = model.forward_sequence(left, right, args.train_iters)
        loss = sequence_loss(predictions, truth, valid, args.gamma)
        optimizer.zero_grad(set_to_none=True)
        loss.backward()
        nn.utils.clip_grad_norm_(model.parameters(), args.clip)
        optimizer.step()
        scheduler.step()
        step += 1
        elapsed += time.perf_counter() - started
        loss_value = float(loss.detach())
        epe_value = float((predictions[-1].detach() - truth).abs()[valid].mean())
        bar.set_postfix(loss=f'{loss_value:.3f}', epe=f'{epe_value:.3f}', lr=f'{scheduler.get_last_lr()[0]:.2e}')
        bar.update()
        if step % args.checkpoint_every == 0 or step == args.num_steps:
            checkpoint(loss_value, epe_value)
    bar.close()

    if args.val_frames >= 0:
        validation = list(simulator(args.data, 'val'))
        validation = validation[:args.val_frames] if args.val_frames else validation
        iters = args.valid_iters or model.config.iters
        metadata['validation'] = {'split': 'val', 'iters': iters, **validate(model.eval(), validation, iters,
                                                                             args.device)}
        checkpoint(loss_value, epe_value)
    return {**metadata, 'steps': step, 'train_time_s': elapsed, 'final_loss': loss_value, 'final_epe_px': epe_value}


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    try:
        result = train(args)
    except ValueError as error:
        print(f'raft-stereo-train: {error}', file=sys.stderr)
        return 2
    line = f'wrote {args.output}: {result["steps"]} steps in {result["train_time_s"] / 60:.1f} min, ' \
           f'final loss {result["final_loss"]:.3f}, train EPE {result["final_epe_px"]:.3f} px'
    if 'validation' in result:
        v = result['validation']
        line += (f'; val ({v["frames"]} frames, {v["iters"]} iters): EPE {v["epe"]:.3f} px, '
                 f'bad-2 {100 * v["bad2"]:.2f} %')
    print(line)
    return 0


def entry_point() -> None:
    sys.exit(main())


if __name__ == '__main__':
    entry_point()

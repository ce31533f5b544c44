"""Training and measuring BaseNet (the base refiner) on YOLO pose data sets (`sim yolo`'s).

Every labelled weed (keypoint visibility 1 or 2, base inside the image; crops skipped: they are
never aimed at) is cut once into a patch of PATCH_CONTEXT times its box's longer side at
PATCH_SIZE pixels. A training sample is that patch seen through a detector-like box, turned by
one of the eight right-angle rotations and flips and a small angle, in another light: the crop the
refiner gets at run time. The box is either the true one moved and resized at random, or, where
training runs a detector over the images first (`proposals`), the box that detector gave the
weed, the second stage trained on the first stage's own boxes as two-stage detectors are: a
detector's errors (a box over part of a plant, or over two) are not a Gaussian jitter. Validation
uses the detector's box where there is one and otherwise the true box with a fixed jitter, no
turning; the measure that matters, the base error on the detector's own boxes of scenes it never
saw, is `detector_base_errors`.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
import math
from pathlib import Path
import time

import cv2
import numpy as np
import torch
import torch.nn.functional as F
from tqdm import tqdm

from weed_detector import checkpoint
from weed_detector.base_refiner import BaseRefiner, crop, crop_class_ids, CROP_FILL, crop_window, to_tensor
from weed_detector.data import IMAGE_SUFFIXES, label_path, read_data_yaml, read_labels
from weed_detector.models import BaseNet, BaseNetConfig

PATCH_CONTEXT = 2.5   # a patch holds 2.5 times the box's longer side: room for a jittered or proposed, turned crop
PATCH_SIZE = 160
PROPOSAL_MIN_IOU = 0.3   # a detection is a weed's proposal if it overlaps the weed's true box at least this much


@dataclass(frozen=True)
class BoxJitter:
    """How far a detector's box is from the true one: centre shift and size change, in box sizes."""

    centre_sigma: float = 0.07
    log_size_sigma: float = 0.12
    max_shift: float = 0.25


@dataclass(frozen=True)
class Photometric:
    """Light and optics changes of a training crop."""

    gain: tuple[float, float] = (0.7, 1.3)
    channel_gain: float = 0.08       # each colour channel's gain in 1 +- this
    blur_probability: float = 0.3
    blur_sigma: tuple[float, float] = (0.3, 1.2)
    noise_probability: float = 0.3
    noise_sigma: float = 4.0         # grey levels
    small_rotation_deg: float = 10.0


@dataclass
class PlantPatches:
    """Patches of labelled weeds and, in patch pixels, their true boxes and bases."""

    patches: np.ndarray              # (N, P, P, 3) uint8
    boxes: np.ndarray                # (N, 4) x_min, y_min, x_max, y_max
    bases: np.ndarray                # (N, 2)
    classes: np.ndarray              # (N,) class ids of the data set
    image_px_per_patch_px: np.ndarray  # (N,) image pixels per patch pixel
    proposals: np.ndarray            # (N, 4) the detector's box of the weed; NaN: none (or no detector ran)

    def __len__(self) -> int:
        return len(self.patches)

    @classmethod
    def from_dataset(cls, data_yaml: str | Path, split: str, progress: bool = True,
                     detect: Callable[[np.ndarray], torch.Tensor] | None = None) -> PlantPatches:
        """The split's weeds; with `detect` (rgb -> (K, 9) detection rows) each weed's best-overlapping detection."""
        from weed_detector.box_losses import iou

        _, splits, class_names, _, _ = read_data_yaml(data_yaml)
        if split not in splits:
            raise ValueError(f'{data_yaml}: no {split} split')
        images = sorted(p for p in splits[split].iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        skipped = crop_class_ids(class_names)
        patches, boxes, bases, classes, scales, proposals = [], [], [], [], [], []
        for image in tqdm(images, desc=f'{split} patches', unit='image', disable=not progress):
            rows = read_labels(label_path(image), len(class_names))
            rows = rows[(rows[:, 7] >= 1) & ~np.isin(rows[:, 0], list(skipped))]
            if not len(rows):
                continue
            bgr = cv2.imread(str(image))
            height, width = bgr.shape[:2]
            rgb = np.ascontiguousarray(bgr[..., ::-1])
            found = detect(rgb)[:, :4] if detect is not None else torch.zeros(0, 4)
            for class_id, cx, cy, w, h, kx, ky, _ in rows.tolist():
                box = np.array([(cx - w / 2) * width, (cy - h / 2) * height, (cx + w / 2) * width,
                                (cy + h / 2) * height])
                x0, y0, side = crop_window(box, PATCH_CONTEXT)
                per_px = PATCH_SIZE / side
                patches.append(crop(rgb, (x0, y0, side), PATCH_SIZE))
                boxes.append((box - [x0, y0, x0, y0]) * per_px)
                bases.append((np.array([kx * width, ky * height]) - [x0, y0]) * per_px)
                classes.append(int(class_id))
                scales.append(1.0 / per_px)
                overlaps = iou(torch.tensor(box, dtype=torch.float32)[None], found) if len(found) else torch.zeros(1)
                best = int(overlaps.argmax())
                proposals.append((found[best].numpy().astype(np.float64) - [x0, y0, x0, y0]) * per_px
                                 if len(found) and overlaps[best] >= PROPOSAL_MIN_IOU else np.full(4, np.nan))
        if not patches:
            raise ValueError(f'{data_yaml}: no labelled weed bases in the {split} split')
        return cls(np.stack(patches), np.array(boxes), np.array(bases), np.array(classes, np.int64),
                   np.array(scales), np.array(proposals))

    @classmethod
    def joined(cls, parts: Sequence[PlantPatches]) -> PlantPatches:
        """The weeds of several data sets as one set (their class ids must mean the same)."""
        return cls(*(np.concatenate([getattr(p, name) for p in parts]) for name in
                     ('patches', 'boxes', 'bases', 'classes', 'image_px_per_patch_px', 'proposals')))

    @property
    def proposed(self) -> np.ndarray:
        """(N,) bool: the weeds the detector boxed."""
        return np.isfinite(self.proposals).all(1)


def jittered_box(box: np.ndarray, rng: np.random.Generator, jitter: BoxJitter) -> np.ndarray:
    """A detector-like box near the true `box`: centre moved and sides rescaled at random."""
    centre, size = (box[:2] + box[2:]) / 2, np.maximum(box[2:] - box[:2], 1.0)
    centre = centre + np.clip(rng.normal(0, jitter.centre_sigma, 2), -jitter.max_shift, jitter.max_shift) * size
    size = size * np.exp(rng.normal(0, jitter.log_size_sigma, 2))
    return np.concatenate([centre - size / 2, centre + size / 2])


def crop_matrix(box: np.ndarray, config: BaseNetConfig, angle_deg: float = 0.0, flip: bool = False
                ) -> tuple[np.ndarray, float]:
    """The 2x3 map from patch pixels to the refiner's crop of `box`, and the crop's side in patch pixels.

    The crop is turned by `angle_deg` about its centre and, with `flip`, mirrored.
    """
    centre = (box[:2] + box[2:]) / 2
    side = config.context * max(float((box[2:] - box[:2]).max()), 1.0)
    theta = math.radians(angle_deg)
    linear = np.array([[math.cos(theta), -math.sin(theta)], [math.sin(theta), math.cos(theta)]])
    linear = (linear @ np.diag([-1.0, 1.0]) if flip else linear) * (config.input_size / side)
    offset = config.input_size / 2 - linear @ centre
    return np.hstack([linear, offset[:, None]]), side


def photometric_change(crop_rgb: np.ndarray, rng: np.random.Generator, photometric: Photometric) -> np.ndarray:
    image = crop_rgb.astype(np.float32)
    if rng.random() < photometric.blur_probability:
        image = cv2.GaussianBlur(image, (0, 0), float(rng.uniform(*photometric.blur_sigma)))
    gains = rng.uniform(*photometric.gain) * (1 + rng.uniform(-1, 1, 3) * photometric.channel_gain)
    image = image * gains.astype(np.float32)
    if rng.random() < photometric.noise_probability:
        image = image + rng.normal(0, photometric.noise_sigma, image.shape).astype(np.float32)
    return np.clip(image, 0, 255).astype(np.uint8)


def samples(plants: PlantPatches, indices: np.ndarray, config: BaseNetConfig, rng: np.random.Generator,
            augment: bool = True, jitter: BoxJitter = BoxJitter(), photometric: Photometric = Photometric(),
            proposal_share: float = 0.5) -> tuple[torch.Tensor, torch.Tensor, np.ndarray]:
    """Crops (B, 3, S, S) of detector-like boxes, true bases in crop sides (B, 2), crop sides in image pixels (B,).

    The box: a weed's detector box (where it has one) with probability `proposal_share` when
    `augment`, always without; otherwise its true box jittered. `augment`: also turned, mirrored and
    relit (training); without, no turning and no light change (validation).
    """
    size = config.input_size
    crops, targets, sides = [], [], []
    proposed = plants.proposed
    for i in indices:
        use_proposal = proposed[i] and (not augment or rng.random() < proposal_share)
        box = plants.proposals[i] if use_proposal else jittered_box(plants.boxes[i], rng, jitter)
        angle = rng.integers(4) * 90.0 + rng.uniform(-1, 1) * photometric.small_rotation_deg if augment else 0.0
        matrix, side = crop_matrix(box, config, angle, augment and bool(rng.integers(2)))
        image = cv2.warpAffine(plants.patches[i], matrix, (size, size), flags=cv2.INTER_LINEAR,
                               borderMode=cv2.BORDER_CONSTANT, borderValue=(CROP_FILL,) * 3)
        crops.append(photometric_change(image, rng, photometric) if augment else image)
        targets.append(matrix[:, :2] @ plants.bases[i] + matrix[:, 2])
        sides.append(side * plants.image_px_per_patch_px[i])
    return to_tensor(np.stack(crops)), torch.tensor(np.array(targets) / size, dtype=torch.float32), np.array(sides)


def base_loss(model: BaseNet, crops: torch.Tensor, targets: torch.Tensor) -> tuple[torch.Tensor, dict[str, float]]:
    """The training loss and its parts.

    L1 on the soft-argmax base (in crop sides, x10), cross-entropy of the heatmap against a one-cell
    Gaussian at the true base, and the confidence head's BCE on whether the base fell within its radius.
    """
    base, logits, confidence = model(crops)
    cells = model.cell_centres
    sigma = 1.0 / model.config.heatmap_size
    gauss_x = torch.exp(-(cells[None, :] - targets[:, :1]) ** 2 / (2 * sigma ** 2))
    gauss_y = torch.exp(-(cells[None, :] - targets[:, 1:]) ** 2 / (2 * sigma ** 2))
    target_map = (gauss_y[:, :, None] * gauss_x[:, None, :]).flatten(1)
    target_map = target_map / target_map.sum(1, keepdim=True).clamp_min(1e-12)
    heatmap_ce = -(target_map * logits.flatten(1).log_softmax(1)).sum(1).mean()
    error = (base - targets).norm(dim=1)
    within = (error.detach() < model.config.confident_within).float()
    location = (base - targets).abs().sum(1).mean() * 10
    confidence_bce = F.binary_cross_entropy_with_logits(confidence, within)
    total = location + 0.1 * heatmap_ce + 0.1 * confidence_bce
    return total, {'location': location.item(), 'heatmap': heatmap_ce.item(), 'confidence': confidence_bce.item()}


@dataclass
class BaseTrainOptions:
    data: Sequence[str]               # data.yaml files, their train splits trained on and val splits validated on
    output: str
    proposals: str = ''               # a detector (shipped name or file) whose boxes are trained on too; '' none
    proposal_share: float = 0.5
    epochs: int = 40
    batch: int = 64
    input_size: int = 64
    context: float = BaseNetConfig.context
    lr: float = 2e-3
    weight_decay: float = 1e-4
    seed: int = 0
    threads: int = 2
    jitter: BoxJitter = field(default_factory=BoxJitter)
    photometric: Photometric = field(default_factory=Photometric)


def validation_errors(model: BaseNet, plants: PlantPatches, batch: int = 256, seed: int = 1) -> np.ndarray:
    """(N,) base errors in image pixels on patches, boxes jittered with a fixed seed (epochs compare)."""
    rng = np.random.default_rng(seed)
    errors = []
    model.eval()
    with torch.inference_mode():
        for start in range(0, len(plants), batch):
            crops, targets, sides = samples(plants, np.arange(start, min(start + batch, len(plants))), model.config,
                                            rng, augment=False)
            base, _, _ = model(crops)
            errors.append((base - targets).norm(dim=1).numpy() * sides)
    return np.concatenate(errors)


def proposal_detector(weights: str, threads: int) -> Callable[[np.ndarray], torch.Tensor]:
    """A detector as the node runs it (rectangular letterbox, score 0.25): rgb -> (K, 9) detection rows."""
    from weed_detector.inference import detect

    torch.set_num_threads(threads)
    model, _ = checkpoint.load(weights, kind='detector')
    model.eval()
    return lambda rgb: detect(model, rgb, model.config.image_size, rect=True)


def train_base_net(options: BaseTrainOptions, progress: bool = True) -> list[dict]:
    """Train on the train split and return the history of epochs.

    After every epoch the validation base error; the best epoch's weights are written to
    `options.output` (fp16, with the data's scene seeds and the validation figures).
    """
    torch.set_num_threads(options.threads)
    torch.manual_seed(options.seed)
    rng = np.random.default_rng(options.seed)
    described = [read_data_yaml(data) for data in options.data]
    class_names = described[0][2]
    if any(names != class_names for _, _, names, _, _ in described):
        raise ValueError(f'the data sets {", ".join(options.data)} name different classes')
    detect = proposal_detector(options.proposals, options.threads) if options.proposals else None
    train_set, val_set = (PlantPatches.joined([PlantPatches.from_dataset(data, split, progress, detect)
                                               for data in options.data]) for split in ('train', 'val'))
    model = BaseNet(BaseNetConfig(input_size=options.input_size, context=options.context))
    optimizer = torch.optim.AdamW(model.parameters(), lr=options.lr, weight_decay=options.weight_decay)
    batches = math.ceil(len(train_set) / options.batch)
    schedule = torch.optim.lr_scheduler.OneCycleLR(optimizer, max_lr=options.lr, total_steps=options.epochs * batches,
                                                   pct_start=0.1)
    history, best = [], math.inf
    started = time.monotonic()
    for epoch in range(options.epochs):
        model.train()
        order = rng.permutation(len(train_set))
        losses = []
        for k in tqdm(range(batches), desc=f'epoch {epoch + 1}/{options.epochs}', unit='batch', leave=False,
                      disable=not progress):
            crops, targets, _ = samples(train_set, order[k * options.batch:(k + 1) * options.batch], model.config,
                                        rng, jitter=options.jitter, photometric=options.photometric,
                                        proposal_share=options.proposal_share)
            loss, _ = base_loss(model, crops, targets)
            optimizer.zero_grad(set_to_none=True)
            loss.backward()
            optimizer.step()
            schedule.step()
            losses.append(loss.item())
        errors = validation_errors(model, val_set)
        row = {'epoch': epoch + 1, 'loss': float(np.mean(losses)), 'val_median_px': float(np.median(errors)),
               'val_p90_px': float(np.percentile(errors, 90)), 'minutes': (time.monotonic() - started) / 60}
        history.append(row)
        if progress:
            tqdm.write(f"epoch {row['epoch']}: loss {row['loss']:.3f}, validation base error median "
                       f"{row['val_median_px']:.2f} px, p90 {row['val_p90_px']:.2f} px (image pixels)")
        if row['val_median_px'] < best:
            best = row['val_median_px']
            Path(options.output).parent.mkdir(parents=True, exist_ok=True)
            checkpoint.save(model, options.output, data=[str(d) for d in options.data],
                            source='; '.join(sorted({source for _, _, _, source, _ in described})),
                            scene_seeds=[spec.get('scene_seeds') for _, _, _, _, spec in described],
                            class_names=list(class_names), proposals=options.proposals,
                            train_plants=len(train_set), val_plants=len(val_set),
                            train_proposed=int(train_set.proposed.sum()), val_proposed=int(val_set.proposed.sum()),
                            epochs=options.epochs,
                            best_epoch=row['epoch'], val_median_px=row['val_median_px'], val_p90_px=row['val_p90_px'],
                            minutes=row['minutes'])
    return history


def detector_base_errors(detect, refiner: BaseRefiner, data_yaml: str | Path, split: str = 'val',
                         progress: bool = True) -> dict:
    """The base error of every labelled weed found by the detector (IoU >= 0.5, any class).

    Of the box centre, the detector's keypoint and the refined keypoint, in image pixels and in box
    sizes (the square root of the true box's area).

    `detect`: rgb -> (K, 9) detection rows (weed_detector.inference.detect with its settings).
    """
    from weed_detector.box_losses import iou

    _, splits, class_names, _, _ = read_data_yaml(data_yaml)
    images = sorted(p for p in splits[split].iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    skipped = crop_class_ids(class_names)
    records = []   # class, box size, errors (centre, detector, refined) in px
    timing = []    # per image with detections: refining seconds, detections
    labelled = 0
    for image in tqdm(images, desc=f'{split} bases', unit='image', disable=not progress):
        rows = read_labels(label_path(image), len(class_names))
        rows = rows[(rows[:, 7] >= 1) & ~np.isin(rows[:, 0], list(skipped))]
        if not len(rows):
            continue
        labelled += len(rows)
        rgb = np.ascontiguousarray(cv2.imread(str(image))[..., ::-1])
        height, width = rgb.shape[:2]
        found = detect(rgb)
        if not len(found):
            continue
        started = time.perf_counter()
        refined = refiner.refine(rgb, found)
        timing.append((time.perf_counter() - started, len(found)))
        for class_id, cx, cy, w, h, kx, ky, _ in rows.tolist():
            box = torch.tensor([(cx - w / 2) * width, (cy - h / 2) * height, (cx + w / 2) * width,
                                (cy + h / 2) * height])
            overlaps = iou(box[None], found[:, :4])
            best = int(overlaps.argmax())
            if overlaps[best] < 0.5:
                continue
            base = np.array([kx * width, ky * height])
            x0, y0, x1, y1 = found[best, :4].tolist()
            centre = np.array([(x0 + x1) / 2, (y0 + y1) / 2])
            estimates = (centre, found[best, 6:8].numpy(), refined[best, 6:8].numpy())
            errors = [float(np.linalg.norm(p - base)) for p in estimates]
            records.append((int(class_id), math.sqrt(w * width * h * height), *errors))
    result = summarise_base_errors(records, class_names, labelled)
    if timing:
        seconds, count = np.array(timing).sum(0)
        result['refine_ms_per_image'] = float(seconds / len(timing) * 1000)
        result['refine_ms_per_detection'] = float(seconds / max(count, 1) * 1000)
    return result


ESTIMATES = ('box_centre', 'detector', 'refined')


def summarise_base_errors(records: list[tuple], class_names: tuple[str, ...], labelled: int) -> dict:
    """Median and 90th percentile per estimate, overall and per class, in px and in box sizes."""
    def summary(rows: list[tuple]) -> dict:
        if not rows:
            return {'bases': 0}
        table = np.array(rows, np.float64)
        out = {'bases': len(rows)}
        for k, name in enumerate(ESTIMATES):
            px, relative = table[:, 2 + k], table[:, 2 + k] / np.maximum(table[:, 1], 1.0)
            out[name] = {'median_px': float(np.median(px)), 'p90_px': float(np.percentile(px, 90)),
                         'median_relative': float(np.median(relative)),
                         'p90_relative': float(np.percentile(relative, 90))}
        return out

    result = {'labelled_bases': labelled, 'all': summary(records), 'per_class': {}}
    for k, name in enumerate(class_names):
        rows = [r for r in records if r[0] == k]
        if rows:
            result['per_class'][name] = summary(rows)
    return result

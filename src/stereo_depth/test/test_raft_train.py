"""RAFT-Stereo training: the sequence loss, augmentation, the error falling on a toy set, resume, the command."""
from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from stereo_depth.raft import build, load
from stereo_depth.raft.augment import StereoAugmentor
from stereo_depth.raft.testing import seeded_model, seeded_pair
from stereo_depth.raft.train import initialise, main, parser, sequence_loss, train, validate
from stereo_depth.stereo_data import simulator

SHIFT_PX = 6  # the toy set's constant disparity
HEIGHT, WIDTH = 64, 160


def _write_pair(folder: Path, name: str, seed: int) -> None:
    """A blurred-noise texture and its copy shifted by SHIFT_PX (x_right = x_left - d), weed_sim layout."""
    rng = np.random.default_rng(seed)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (HEIGHT, WIDTH + SHIFT_PX, 3)).astype(np.float32), (0, 0), 1.5)
    texture = cv2.normalize(texture, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    left, right = texture[:, :WIDTH], texture[:, SHIFT_PX:]
    disparity = np.full((HEIGHT, WIDTH), SHIFT_PX, np.float32)
    disparity[:, :SHIFT_PX] = 0  # unknown, as the simulator marks it
    folder.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(folder / f'{name}_left.png'), left[..., ::-1])
    cv2.imwrite(str(folder / f'{name}_right.png'), right[..., ::-1])
    np.save(folder / f'{name}_disparity.npy', disparity)


@pytest.fixture(scope='module')
def toy_set(tmp_path_factory) -> Path:
    root = tmp_path_factory.mktemp('toy_stereo')
    for index in range(3):
        _write_pair(root / 'train', f'scene{index:05d}_f00', index)
    _write_pair(root / 'val', 'scene00099_f00', 99)
    return root


def _args(toy_set: Path, output: Path, steps: int, *extra: str):
    return parser().parse_args(['--data', str(toy_set), '--output', str(output), '--preset', 'realtime',
                                '--batch_size', '2', '--image_size', '64', '128', '--num_steps', str(steps),
                                '--train_iters', '3', '--valid_iters', '3', '--lr', '0.0005', '--threads', '1',
                                '--checkpoint_every', '4', *extra])


def test_sequence_loss_weights_follow_the_official_gamma():
    truth = torch.zeros(1, 1, 2, 2)
    valid = torch.ones_like(truth, dtype=torch.bool)
    predictions = [torch.full_like(truth, 1.0) for _ in range(16)]
    # 16 predictions use gamma itself: sum of 0.9**k, k = 0..15 = (1 - 0.9**16) / 0.1.
    assert float(sequence_loss(predictions, truth, valid)) == pytest.approx((1 - 0.9 ** 16) / 0.1, rel=1e-6)
    # Whatever the count, the first weighs gamma**15 and the last 1.
    first_only = [torch.full_like(truth, 1.0)] + [truth.clone() for _ in range(6)]
    assert float(sequence_loss(first_only, truth, valid)) == pytest.approx(0.9 ** 15, rel=1e-6)
    # Invalid pixels do not count, however wrong.
    wrong = [torch.tensor([[[[1.0, 100.0], [1.0, 1.0]]]])]
    valid[0, 0, 0, 1] = False
    assert float(sequence_loss(wrong, truth, valid)) == pytest.approx(1.0)


def test_sequence_ends_with_the_inference_result():
    model = seeded_model('realtime')
    left, right = (torch.from_numpy(image).permute(2, 0, 1)[None].float() for image in seeded_pair(64, 128, 1))
    with torch.inference_mode():
        sequence = model.forward_sequence(left, right, 3)
        final = model(left, right, 3)
    assert len(sequence) == 3 and sequence[-1].shape == final.shape == (1, 1, 64, 128)
    assert torch.equal(sequence[-1], final)
    assert not torch.equal(sequence[0], final)  # each iteration refines the estimate


def test_augmentation_scales_disparity_with_the_images():
    rng = np.random.default_rng(0)
    left = rng.integers(0, 255, (100, 200, 3), dtype=np.uint8)
    truth = np.full((100, 200), 10.0, np.float32)
    augment = StereoAugmentor((64, 96), spatial_scale=(0.5, 0.5), stretch_prob=0.0)  # exactly 2**0.5 zoom
    crop_left, crop_right, crop_truth = augment(left, left.copy(), truth, rng)
    assert crop_left.shape == crop_right.shape == (64, 96, 3) and crop_truth.shape == (64, 96)
    np.testing.assert_allclose(crop_truth, 10.0 * 2 ** 0.5, rtol=1e-3)  # x-zoom 283/200 = 1.415


def test_training_lowers_the_error_and_writes_a_loadable_checkpoint(toy_set, tmp_path):
    output = tmp_path / 'toy.pt'
    held_out = list(simulator(toy_set, 'val'))
    torch.manual_seed(1234)  # the fresh model train() starts from (its --seed)
    untrained = validate(initialise(build('realtime')), held_out, 3, 'cpu')['epe']
    train(_args(toy_set, output, 12))
    _, metadata = load(output)
    assert metadata['steps'] == 12 and metadata['data']['frames'] == 3 and metadata['preset'] == 'realtime'
    assert metadata['options']['train_iters'] == 3 and metadata['train_time_s'] > 0
    validation = metadata['validation']
    assert validation['frames'] == 1 and validation['iters'] == 3 and 0.0 <= validation['bad2'] <= 1.0
    # Measured: 5.8 px untrained (about the 6 px shift), 1.5 px after 12 steps; half leaves margin.
    assert validation['epe'] < 0.5 * untrained
    assert output.stat().st_size < 25e6  # fp16 weights


def test_resume_continues_the_same_run(toy_set, tmp_path):
    straight, split = tmp_path / 'straight.pt', tmp_path / 'split.pt'
    train(_args(toy_set, straight, 4, '--val_frames', '-1'))
    train(_args(toy_set, split, 2, '--val_frames', '-1', '--checkpoint_every', '2'))
    halfway = _trained_weights(split)
    # Resume with the full step count: the one-cycle schedule spans --num_steps.
    resumed = train(_args(toy_set, split, 4, '--val_frames', '-1', '--resume'))
    assert resumed['steps'] == 4 and load(split)[1]['steps'] == 4
    end, resumed_end = _trained_weights(straight), _trained_weights(split)

    def distance(x: dict[str, torch.Tensor], y: dict[str, torch.Tensor]) -> float:
        return float(sum((x[k] - y[k]).abs().sum() for k in x) / sum(v.numel() for v in x.values()))

    # Per-step seeding gives the resumed run the same crops: it ends where the straight run does up to
    # threaded round-off (measured 0 here), far closer than its last two steps moved the weights.
    assert distance(end, resumed_end) < 0.01 * distance(end, halfway)


def _trained_weights(checkpoint: Path) -> dict[str, torch.Tensor]:
    """The fp32 trainable weights in a checkpoint's training state (OUTPUT.resume)."""
    state = torch.load(checkpoint.with_name(checkpoint.name + '.resume'), weights_only=True)['model']
    return {k: v for k, v in state.items() if v.is_floating_point() and 'running' not in k}


def test_command_help_and_bad_options(toy_set, tmp_path, capsys):
    with pytest.raises(SystemExit) as exited:
        main(['--help'])
    assert exited.value.code == 0
    text = capsys.readouterr().out
    for option in ('--batch_size', '--lr', '--num_steps', '--image_size', '--train_iters', '--wdecay',
                   '--preset', '--restore_ckpt', '--resume'):
        assert option in text
    assert main(['--data', str(toy_set), '--output', str(tmp_path / 'x.pt'), '--image_size', '60', '128']) == 2
    assert 'multiples of 32' in capsys.readouterr().err
    assert main(['--data', str(tmp_path), '--output', str(tmp_path / 'x.pt')]) == 2
    assert 'no *_left.png' in capsys.readouterr().err

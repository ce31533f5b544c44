"""The raft-stereo command end to end, with the official demo's option names."""
from __future__ import annotations

import subprocess
import sys

import numpy as np
from PIL import Image
import pytest
import torch

from stereo_depth.raft import preset, RAFTStereoEstimator, save
from stereo_depth.raft.cli import entry_point
from stereo_depth.raft.testing import seeded_model, seeded_pair, seeded_state_dict


@pytest.fixture
def scene(tmp_path):
    """Two scenes in the official demo's layout (<scene>/im0.png, im1.png), 48x80 RGB."""
    for index, name in enumerate(['plant', 'soil']):
        left, right = seeded_pair(48, 80, seed=index)
        (tmp_path / name).mkdir()
        Image.fromarray(left).save(tmp_path / name / 'im0.png')
        Image.fromarray(right).save(tmp_path / name / 'im1.png')
    return tmp_path


def test_command_writes_disparity_and_colour_image_per_pair(scene, tmp_path):
    save(seeded_model('realtime'), tmp_path / 'weights.pt')
    result = subprocess.run(
        [sys.executable, '-m', 'stereo_depth.raft.cli', '--left', str(scene / '*' / 'im0.png'),
         '--right', str(scene / '*' / 'im1.png'), '--weights', str(tmp_path / 'weights.pt'),
         '--iters', '2', '--output', str(tmp_path / 'out'), '--threads', '2'],
        capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    expected = RAFTStereoEstimator(tmp_path / 'weights.pt', iters=2)(*seeded_pair(48, 80, seed=1))
    disparity = np.load(tmp_path / 'out' / 'soil.npy')
    assert disparity.shape == (48, 80) and disparity.dtype == np.float32
    np.testing.assert_allclose(disparity, expected, rtol=0, atol=1e-5)
    with Image.open(tmp_path / 'out' / 'plant.png') as colour:
        assert colour.size == (80, 48) and colour.mode == 'RGB'


def test_official_checkpoint_with_official_option_names(scene, tmp_path, capsys):
    torch.save({'module.' + k: v for k, v in seeded_state_dict(preset('realtime')).items()}, tmp_path / 'rt.pth')
    code = entry_point(['-l', str(scene / 'plant' / 'im0.png'), '-r', str(scene / 'plant' / 'im1.png'),
                        '--restore_ckpt', str(tmp_path / 'rt.pth'), '--valid_iters', '1',
                        '--shared_backbone', '--n_downsample', '3', '--n_gru_layers', '2', '--slow_fast_gru',
                        '--output_directory', str(tmp_path / 'out')])
    assert code == 0
    # A single pair in its own folder is named after the folder, as in the official demo.
    assert (tmp_path / 'out' / 'plant.npy').is_file()


def test_without_weights_the_command_refuses_clearly(scene, capsys):
    code = entry_point(['--left', str(scene / 'plant' / 'im0.png'), '--right', str(scene / 'plant' / 'im1.png')])
    assert code == 2
    assert '--weights is required' in capsys.readouterr().err


def test_unmatched_globs_are_refused(scene, tmp_path, capsys):
    save(seeded_model('realtime'), tmp_path / 'weights.pt')
    code = entry_point(['--left', str(scene / '*' / 'im0.png'), '--right', str(scene / 'plant' / 'im1.png'),
                        '--weights', str(tmp_path / 'weights.pt')])
    assert code == 2
    assert '2 left images' in capsys.readouterr().err


def test_official_flags_of_a_released_model_select_its_preset():
    from stereo_depth.raft.cli import _config, parser
    common = ['-l', 'a.png', '-r', 'b.png']
    realtime_flags = ['--shared_backbone', '--n_downsample', '3', '--n_gru_layers', '2', '--slow_fast_gru']
    assert _config(parser().parse_args(common + realtime_flags)) == preset('realtime')  # so 7 iterations
    assert _config(parser().parse_args(common + ['--preset', 'realtime'])) == 'realtime'
    assert _config(parser().parse_args(common)) is None  # inferred from the weights file
    custom = _config(parser().parse_args(common + ['--corr_radius', '2']))
    assert custom == preset('middlebury').with_options(corr_radius=2)

"""The stereo-eval command (SGBM backend) and the stereo data readers."""
from __future__ import annotations

import json

import cv2
import numpy as np
import pytest

from stereo_depth import evaluation_cli
from stereo_depth.stereo_data import cones, middlebury_2014, open_dataset, read_pfm, simulator


def write_sim_export(root, names=('scene00001_f00', 'scene00001_f01'), disparity: float = 9.0):
    """A tiny folder in weed_sim's stereo export layout: a textured pair shifted by `disparity`, GT 0 = unknown."""
    folder = root / 'val'
    folder.mkdir(parents=True)
    rng = np.random.default_rng(1)
    for name in names:
        texture = cv2.GaussianBlur(rng.uniform(0, 255, (80, 200)).astype(np.float32), (0, 0), 1.2)
        texture = cv2.normalize(texture, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
        left = texture[:, 20:180]
        right = texture[:, 20 + int(disparity):180 + int(disparity)]
        cv2.imwrite(str(folder / f'{name}_left.png'), np.dstack([left] * 3))
        cv2.imwrite(str(folder / f'{name}_right.png'), np.dstack([right] * 3))
        truth = np.full(left.shape, disparity, np.float32)
        truth[:10] = 0.0  # unknown rows
        np.save(folder / f'{name}_disparity.npy', truth)


def test_simulator_export_reads_as_rgb_with_nan_for_unknown(tmp_path):
    write_sim_export(tmp_path)
    samples = list(simulator(tmp_path, 'val'))
    assert [s.name for s in samples] == ['scene00001_f00', 'scene00001_f01']
    sample = samples[0]
    assert sample.left.shape == (80, 160, 3) and sample.left.dtype == np.uint8
    assert np.isnan(sample.disparity[:10]).all() and (sample.disparity[10:] == 9.0).all()
    assert sample.mask is None and sample.search_range() == 16


def test_cones_reader(shared_data):
    sample = next(cones(shared_data))
    assert sample.left.shape == (375, 450) and sample.mask.dtype == bool
    assert 0.8 < sample.mask.mean() < 0.9  # share of non-occluded pixels
    assert np.nanmax(sample.disparity) == 55.0 and not np.isinf(sample.disparity).any()


def test_table_on_a_simulator_export(tmp_path, capsys):
    write_sim_export(tmp_path)
    assert evaluation_cli.main(['--backend', 'sgbm', '--data', str(tmp_path)]) == 0
    lines = capsys.readouterr().out.splitlines()
    assert lines[0] == 'sgbm' and lines[1].split()[:3] == ['scene', 'EPE', 'px']
    assert [line.split()[0] for line in lines[2:]] == ['scene00001_f00', 'scene00001_f01', 'mean']
    epe = float(lines[-1].split()[1])
    assert epe < 0.1  # an integer shift of a sharp texture: measured 0.004 px


def test_json_and_images_on_cones(shared_data, tmp_path, capsys):
    status = evaluation_cli.main(['--backend', 'sgbm', '--data', 'cones', '--json', '--output', str(tmp_path),
                                  '--shared-data', str(shared_data)])
    assert status == 0
    report = json.loads(capsys.readouterr().out)
    [table] = report['tables']
    assert table['backend'] == 'sgbm' and [s['name'] for s in table['scenes']] == ['cones']
    mean = table['mean']
    # Measured: bad-2 2.13 %, density 87.8 % (non-occluded, 64 disparities from Cones' calib.txt).
    assert mean['bad2'] < 0.03 and mean['density'] > 0.84
    assert set(mean) >= {'epe', 'bad1', 'bad2', 'bad3', 'd1', 'bad2_all', 'density', 'time_s'}
    assert json.loads((tmp_path / 'metrics.json').read_text()) == report
    for suffix in ('disparity', 'error'):
        image = cv2.imread(str(tmp_path / 'sgbm' / f'cones_{suffix}.png'))
        assert image.shape == (375, 450, 3)


def test_bad_data_is_one_clear_error(tmp_path, capsys):
    assert evaluation_cli.main(['--backend', 'sgbm', '--data', str(tmp_path / 'absent')]) == 2
    assert 'neither one of' in capsys.readouterr().err
    assert evaluation_cli.main(['--backend', 'sgbm', '--data', 'cones', '--shared-data', str(tmp_path)]) == 2
    assert 'stereo-gt/cones' in capsys.readouterr().err
    (tmp_path / 'val').mkdir()
    assert evaluation_cli.main(['--backend', 'sgbm', '--data', str(tmp_path)]) == 2
    assert 'no *_left.png' in capsys.readouterr().err


def test_open_dataset_names(shared_data):
    assert next(open_dataset('cones', shared_data)).name == 'cones'
    assert next(open_dataset('aloe', shared_data)).left.shape == (1110, 1282, 3)


def write_middlebury_2014(folder, disparity: float = 6.0, ndisp: int = 32):
    """A tiny scene in the Middlebury 2014 layout: a textured pair shifted by `disparity`, two unknown rows."""
    folder.mkdir(parents=True)
    rng = np.random.default_rng(2)
    texture = cv2.GaussianBlur(rng.uniform(0, 255, (60, 160)).astype(np.float32), (0, 0), 1.2)
    texture = cv2.normalize(texture, None, 0, 255, cv2.NORM_MINMAX).astype(np.uint8)
    left, right = texture[:, 20:140], texture[:, 20 + int(disparity):140 + int(disparity)]
    cv2.imwrite(str(folder / 'im0.png'), np.dstack([left] * 3))
    cv2.imwrite(str(folder / 'im1.png'), np.dstack([right] * 3))
    truth = np.full(left.shape, disparity, np.float32)
    truth[-2:] = np.inf       # the last rows unknown: stored first, PFM runs bottom to top
    with open(folder / 'disp0GT.pfm', 'wb') as stream:
        stream.write(b'Pf\n%d %d\n-1.0\n' % (truth.shape[1], truth.shape[0]))
        stream.write(np.flipud(truth).astype('<f4').tobytes())
    mask = np.full(left.shape, 255, np.uint8)
    mask[:, :10] = 128        # occluded
    cv2.imwrite(str(folder / 'mask0nocc.png'), mask)
    (folder / 'calib.txt').write_text(f'cam0=[1 0 0; 0 1 0; 0 0 1]\nndisp={ndisp}\nwidth=120\n')


def test_a_middlebury_2014_scene_reads_top_row_first_with_its_mask_and_range(tmp_path):
    write_middlebury_2014(tmp_path / 'Tiny')
    assert np.isinf(read_pfm(tmp_path / 'Tiny' / 'disp0GT.pfm')[-2:]).all()
    [sample] = middlebury_2014(tmp_path / 'Tiny')
    assert sample.name == 'Tiny' and sample.left.shape == (60, 120, 3)
    assert np.isnan(sample.disparity[-2:]).all() and (sample.disparity[:-2] == 6.0).all()
    assert sample.mask[:, :10].sum() == 0 and sample.mask[:, 10:].all() and sample.search_range() == 32
    (tmp_path / 'Empty').mkdir()
    with pytest.raises(ValueError, match='no im0.png, im1.png, disp0GT.pfm'):
        next(middlebury_2014(tmp_path / 'Empty'))


def test_real_is_every_scene_folder_and_motorcycle_with_a_table_each_and_a_report(tmp_path, capsys):
    shared = tmp_path / 'shared'
    write_middlebury_2014(shared / 'stereo-gt' / 'Tiny')
    status = evaluation_cli.main(['--backend', 'sgbm', '--data', 'real', '--shared-data', str(shared), '--json',
                                  '--output', str(tmp_path / 'out')])
    assert status == 0
    [table] = json.loads(capsys.readouterr().out)['tables']
    assert [s['name'] for s in table['scenes']] == ['Tiny', 'motorcycle']
    tiny, motorcycle = table['scenes']
    # An integer shift of a sharp texture; SGBM leaves the first ndisp = 32 of its 120 columns unmatched.
    assert tiny['epe'] < 0.1 and tiny['density'] > 0.75
    assert motorcycle['bad2'] < 0.08                          # measured 5.1 % (results.md, Table 7)
    report = (tmp_path / 'out' / 'report.md').read_text()
    assert '| scene | sgbm |' in report and '| Tiny | ' in report and '## sgbm' in report
    assert (tmp_path / 'out' / 'sgbm' / 'Tiny_error.png').is_file()


def test_without_shared_data_real_is_motorcycle_alone_and_says_so(tmp_path, capsys):
    assert evaluation_cli.main(['--backend', 'sgbm', '--data', 'real', '--shared-data', str(tmp_path), '--json']) == 0
    captured = capsys.readouterr()
    assert 'Motorcycle alone' in captured.err
    assert [s['name'] for s in json.loads(captured.out)['tables'][0]['scenes']] == ['motorcycle']


def test_missing_raft_weights_are_one_clear_error(tmp_path, capsys):
    assert evaluation_cli.main(['--backend', 'sgbm', 'raft', '--weights', str(tmp_path / 'none.pth'),
                                '--data', 'motorcycle']) == 2
    assert 'none.pth not found' in capsys.readouterr().err

"""RAFT-Stereo architecture: the official checkpoint layout, config checks, correlation, padding."""
from __future__ import annotations

import json
import math
from pathlib import Path

import pytest
import torch

from stereo_depth.raft import build, preset, raft_stereo_middlebury, raft_stereo_realtime, RAFTStereoConfig
from stereo_depth.raft.correlation import CorrelationPyramid
from stereo_depth.raft.padding import Padding

DATA = Path(__file__).parent / 'data' / 'raft'


@pytest.mark.parametrize('spec_name, builder',
                         [('default', raft_stereo_middlebury), ('realtime', raft_stereo_realtime)])
def test_state_dict_is_the_official_layout(spec_name, builder):
    # spec_*.json: copies of /work/shared/spec/raft-stereo-checkpoint/ (official commit 6068c1a, DataParallel keys).
    spec = json.loads((DATA / f'spec_{spec_name}.json').read_text())
    model = builder()
    ours = [[key, list(value.shape), str(value.dtype)] for key, value in model.state_dict().items()]
    official = [[key.removeprefix('module.'), shape, dtype] for key, shape, dtype in spec['keys']]
    assert ours == official
    assert sum(p.numel() for p in model.parameters()) == spec['num_parameters']  # 11,116,176 / 9,865,568


def test_presets_use_the_official_argument_values():
    realtime = preset('realtime')
    assert (realtime.shared_backbone, realtime.n_downsample, realtime.n_gru_layers, realtime.slow_fast_gru,
            realtime.iters) == (True, 3, 2, True, 7)
    assert preset('middlebury') == RAFTStereoConfig()
    assert RAFTStereoConfig.from_dict(realtime.to_dict()) == realtime


@pytest.mark.parametrize('options, message', [
    ({'hidden_dims': (64, 128, 128)}, 'hidden_dims\\[0\\] must equal'),
    ({'context_norm': 'layer'}, 'context_norm'),
    ({'n_gru_layers': 4}, 'n_gru_layers'),
    ({'iters': 0}, 'iters'),
])
def test_invalid_config_is_refused(options, message):
    with pytest.raises(ValueError, match=message):
        RAFTStereoConfig(**options)


def test_unknown_preset_is_refused():
    with pytest.raises(ValueError, match="unknown RAFT-Stereo preset 'fast'"):
        build('fast')


def test_correlation_lookup_interpolates_and_reads_zero_outside():
    torch.manual_seed(0)
    fmap1, fmap2 = torch.randn(1, 8, 2, 6), torch.randn(1, 8, 2, 6)
    pyramid = CorrelationPyramid(fmap1, fmap2, levels=2, radius=1)
    direct = torch.einsum('dhw,dhv->hwv', fmap1[0], fmap2[0]) / math.sqrt(8)  # row h, left x=w, right x=v
    flow = torch.full((1, 1, 2, 6), -0.25)
    corr = pyramid(flow)  # taps at x - 0.25 + k, k = -1, 0, 1, level 0 first
    assert corr.shape == (1, 6, 2, 6)
    x = 3  # tap k=0 at 2.75: a quarter of column 2, three quarters of column 3
    assert torch.allclose(corr[0, 1, 1, x], 0.25 * direct[1, x, 2] + 0.75 * direct[1, x, 3], atol=1e-6)
    # At x=0 the k=-1 tap (at -1.25) lies wholly outside the row: zero, as grid_sample's zero padding.
    assert corr[0, 0, 0, 0] == 0
    far = pyramid(torch.full((1, 1, 2, 6), -100.0))
    assert torch.count_nonzero(far) == 0


def test_padding_matches_the_official_demo_and_round_trips():
    padding = Padding.for_size(401, 630)
    # InputPadder(divis_by=32): 15 rows -> 7 top, 8 bottom; 10 columns -> 5 and 5.
    assert padding == Padding(left=5, right=5, top=7, bottom=8)
    images = torch.rand(2, 3, 401, 630)
    padded = padding.pad(images)
    assert padded.shape == (2, 3, 416, 640)
    assert torch.equal(padded[..., 0, 5:-5], padded[..., 7, 5:-5])  # replicated border rows
    assert torch.equal(padding.crop(padded), images)
    assert Padding.for_size(64, 40, min_width=64) == Padding(left=12, right=12, top=0, bottom=0)

"""Loading official RAFT-Stereo .pth files unchanged, refusing others clearly, and our own format."""
from __future__ import annotations

import pytest
import torch

from stereo_depth.raft import load, preset, save
from stereo_depth.raft.testing import seeded_model, seeded_state_dict


def _official_file(path, name, prefix='module.'):
    # What the official train_stereo.py writes: the DataParallel model's state_dict.
    torch.save({prefix + key: value for key, value in seeded_state_dict(preset(name)).items()}, path)
    return path


@pytest.mark.parametrize('name', ['middlebury', 'realtime'])
@pytest.mark.parametrize('prefix', ['module.', ''])
def test_official_checkpoint_loads_strictly_with_its_preset_inferred(tmp_path, name, prefix):
    model, metadata = load(_official_file(tmp_path / 'raftstereo.pth', name, prefix))
    assert metadata['source'] == 'official' and metadata['preset'] == name
    assert model.config == preset(name)
    assert not model.training
    reference = seeded_state_dict(preset(name))
    assert all(torch.equal(value, reference[key]) for key, value in model.state_dict().items())


def test_checkpoint_of_another_shape_is_refused_naming_the_keys(tmp_path):
    state = {'module.' + k: v for k, v in seeded_state_dict(preset('realtime')).items()}
    state['module.update_block.mask.2.weight'] = torch.zeros(10, 256, 1, 1)
    del state['module.conv2.1.bias']
    torch.save(state, tmp_path / 'other.pth')
    with pytest.raises(ValueError, match='matches no RAFT-Stereo preset') as error:
        load(tmp_path / 'other.pth')
    message = str(error.value)
    assert 'missing conv2.1.bias' in message
    assert 'update_block.mask.2.weight: checkpoint [10, 256, 1, 1] vs model [576, 256, 1, 1]' in message


def test_explicit_preset_that_does_not_fit_is_refused(tmp_path):
    path = _official_file(tmp_path / 'raftstereo-realtime.pth', 'realtime')
    with pytest.raises(ValueError, match='does not fit RAFT-Stereo .*missing fnet.conv1.weight'):
        load(path, 'middlebury')


def test_not_a_checkpoint_is_refused(tmp_path):
    torch.save({'epoch': 3}, tmp_path / 'junk.pth')
    with pytest.raises(ValueError, match='neither a RAFT-Stereo state_dict'):
        load(tmp_path / 'junk.pth')
    with pytest.raises(ValueError, match='no weights file'):
        load(tmp_path / 'missing.pth')


def test_own_format_round_trips_config_metadata_and_fp16_weights(tmp_path):
    model = seeded_model('realtime', seed=5)
    save(model, tmp_path / 'ours.pt', trained_on='nothing (seeded test weights)', epochs=0)
    official_size = _official_file(tmp_path / 'official.pth', 'realtime').stat().st_size
    assert (tmp_path / 'ours.pt').stat().st_size < 0.55 * official_size  # fp16: about half
    loaded, metadata = load(tmp_path / 'ours.pt')
    assert metadata == {'trained_on': 'nothing (seeded test weights)', 'epochs': 0, 'source': 'weedbot'}
    assert loaded.config == model.config
    restored_state = loaded.state_dict()
    for key, value in model.state_dict().items():
        restored = restored_state[key]
        assert restored.dtype == value.dtype
        assert torch.allclose(restored, value, rtol=1e-3, atol=1e-4), key  # fp16 round-off
    # Iterations are a run-time choice; another architecture is refused.
    assert load(tmp_path / 'ours.pt', preset('realtime').with_options(iters=3))[0].config.iters == 3
    with pytest.raises(ValueError, match='holds a model of configuration'):
        load(tmp_path / 'ours.pt', 'middlebury')

"""Detector architectures: counts of Table 3's seven rows, contract, CBAM as Woo et al."""
from __future__ import annotations

import pytest
import torch

from weed_detector.complexity import gflops, parameter_count
from weed_detector.models import ablation_config, Detector, DetectorConfig, mcs_yolov8, yolov8n
from weed_detector.models.blocks import CBAM, ChannelAttention

ROWS = ('', 'M', 'C', 'S', 'MC', 'MS', 'MCS')


@pytest.fixture(scope='module')
def counts():
    result = {}
    for row in ROWS:
        model = Detector(ablation_config(row))
        result[row] = (parameter_count(model), gflops(model, 640))
    return result


def test_yolov8n_matches_the_reference_implementation(counts):
    params, flops = counts['']
    assert params == 3_012_018  # ultralytics YOLOv8n with 6 classes, counted the same way
    assert 8.0 < flops < 8.3


def test_mcs_yolov8_is_within_ten_percent_of_the_paper(counts):
    params, flops = counts['MCS']
    assert abs(params / 1.6e6 - 1) < 0.10, params
    assert abs(flops / 4.3 - 1) < 0.10, flops


def test_ablation_rows_change_what_they_should(counts):
    assert counts['S'] == counts['']            # Shape-IoU is a loss: the network is YOLOv8n's
    assert counts['MS'] == counts['M'] and counts['MCS'] == counts['MC']
    assert counts['C'][0] > counts[''][0]       # CBAM adds parameters and a little compute
    assert counts['M'][0] < 0.6 * counts[''][0]  # the MobileNetV3 backbone roughly halves the model
    assert counts['M'][1] < 0.6 * counts[''][1]


def test_output_contract_in_both_modes():
    model = mcs_yolov8()
    images = torch.rand(2, 3, 256, 320)
    model.train()
    maps = model(images)
    assert [tuple(m.shape) for m in maps] == [(2, 64 + 6, 256 // s, 320 // s) for s in (8, 16, 32)]
    model.eval()
    with torch.no_grad():
        decoded = model(images)
    anchors = sum((256 // s) * (320 // s) for s in (8, 16, 32))
    assert decoded.shape == (2, 4 + 6, anchors)
    boxes, scores = decoded[:, :4], decoded[:, 4:]
    assert torch.all(boxes[:, 2] >= boxes[:, 0]) and torch.all(boxes[:, 3] >= boxes[:, 1])
    assert torch.all((scores >= 0) & (scores <= 1))


def test_config_round_trips_and_rejects_unknown_modules():
    config = ablation_config('MC', class_names=('crop', 'weed'))
    assert DetectorConfig.from_dict(config.to_dict()) == config
    assert config.num_classes == 2 and config.mobilenet and config.cbam and not config.shape_iou
    assert yolov8n().config.variant == 'yolov8n' and mcs_yolov8().config.variant == 'mcs-yolov8'
    with pytest.raises(ValueError, match='unknown ablation module'):
        ablation_config('MX')


def test_cbam_channel_attention_uses_average_and_max_pooling():
    torch.manual_seed(0)
    attention = ChannelAttention(8, reduction=2)
    x = torch.rand(1, 8, 4, 4)
    spiked = x.clone()
    spiked[0, 3, 0, 0] = 5.0                       # changes channel 3's max much more than its mean
    same_mean = spiked.clone()
    same_mean[0, 3, 0, 1] -= spiked[0, 3].sum() - x[0, 3].sum()  # restore channel 3's mean exactly
    assert torch.allclose(same_mean[0, 3].mean(), x[0, 3].mean())
    gate = lambda t: attention(t) / t               # noqa: E731 - the per-channel gate
    # The max-pooled path must see the spike although the mean is unchanged.
    assert not torch.allclose(gate(same_mean)[0, :, 2, 2], gate(x)[0, :, 2, 2])


def test_cbam_is_channel_then_spatial_and_keeps_shape():
    block = CBAM(32)
    x = torch.rand(2, 32, 10, 12)
    assert block(x).shape == x.shape
    assert list(dict(block.named_children())) == ['channel', 'spatial']


def test_info_command_prints_one_json_object(capsys, counts):
    import json

    from weed_detector.cli import main
    main(['info', '--model', 'mcs-yolov8', '--imgsz', '640', '--json'])
    info = json.loads(capsys.readouterr().out)
    assert (info['params'], pytest.approx(info['gflops'], abs=1e-3)) == (counts['MCS'][0], counts['MCS'][1])
    main(['info', '--ablation', 'C', '--json'])
    assert json.loads(capsys.readouterr().out)['params'] == counts['C'][0]

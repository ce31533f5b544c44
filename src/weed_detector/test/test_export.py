"""ONNX export: the same detections as torch."""
from __future__ import annotations

from pathlib import Path

import cv2
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import Image
import torch

from weed_bag import BagReader
from weed_common.images import to_rgb
from weed_detector import checkpoint
from weed_detector.box_losses import iou
from weed_detector.cli import main as cli_main
from weed_detector.export import export_onnx, OnnxDetector, quantize_int8
from weed_detector.inference import detect
from weed_detector.models import ablation_config, Detector


def test_onnx_outputs_equal_torch(tmp_path):
    torch.manual_seed(0)
    for modules in ('', 'MCS'):
        model = Detector(ablation_config(modules, image_size=160)).eval()
        onnx_model = OnnxDetector(export_onnx(model, tmp_path / f'{modules or "v8n"}.onnx'))
        images = torch.rand(2, 3, 160, 160)  # batch 2 through a batch-dynamic graph
        with torch.no_grad():
            expected = model(images)
        assert torch.allclose(onnx_model(images), expected, atol=1e-4, rtol=0)


def test_one_graph_runs_square_and_rectangular_inputs(tmp_path):
    torch.manual_seed(0)
    model = Detector(ablation_config('MCS', image_size=160, keypoints=1)).eval()
    onnx_model = OnnxDetector(export_onnx(model, tmp_path / 'mcs.onnx'), keypoints=1)
    assert onnx_model.input_size is None   # any shape
    for height, width in ((160, 160), (96, 160), (160, 224)):
        images = torch.rand(1, 3, height, width)
        with torch.no_grad():
            expected = model(images)
        assert onnx_model(images).shape == expected.shape
        assert torch.allclose(onnx_model(images), expected, atol=1e-4, rtol=0)


def test_int8_graph_finds_what_the_float_graph_finds(tmp_path):
    model, _ = checkpoint.load(checkpoint.shipped_weights())
    bag = Path(__file__).resolve().parents[3] / 'bags' / 'sim_static_300mm'
    images = [to_rgb(deserialize_message(m.data, Image)) for m in BagReader(bag).messages(['/stereo/left/image_rect'])]
    for k, rgb in enumerate(images):
        cv2.imwrite(str(tmp_path / f'{k}.png'), rgb[..., ::-1])
    float_graph = export_onnx(model, tmp_path / 'sim.onnx')
    int8 = OnnxDetector(quantize_int8(float_graph, tmp_path / 'sim.int8.onnx', sorted(tmp_path.glob('*.png')), 320),
                        keypoints=1)
    assert (tmp_path / 'sim.int8.onnx').stat().st_size < 0.5 * float_graph.stat().st_size
    fp32 = OnnxDetector(float_graph, keypoints=1)
    for rgb in images:
        expected = detect(fp32, rgb, 320, rect=True)
        found = detect(int8, rgb, 320, rect=True)
        assert len(expected) and abs(len(found) - len(expected)) <= 1
        matched = iou(expected[:, None, :4], found[None, :, :4]).max(1).values
        assert (matched > 0.6).all()   # the same plants; the mAP change is measured by val --int8


def test_export_command_writes_next_to_the_weights(tmp_path, capsys):
    checkpoint.save(Detector(ablation_config('MC', image_size=96)), tmp_path / 'best.pt')
    cli_main(['export', '--weights', str(tmp_path / 'best.pt')])
    assert (tmp_path / 'best.onnx').is_file() and 'wrote' in capsys.readouterr().out

"""ONNX export: the same detections as torch."""
from __future__ import annotations

import torch

from weed_detector import checkpoint
from weed_detector.cli import main as cli_main
from weed_detector.export import export_onnx, OnnxDetector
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


def test_export_command_writes_next_to_the_weights(tmp_path, capsys):
    checkpoint.save(Detector(ablation_config('MC', image_size=96)), tmp_path / 'best.pt')
    cli_main(['export', '--weights', str(tmp_path / 'best.pt')])
    assert (tmp_path / 'best.onnx').is_file() and 'wrote' in capsys.readouterr().out

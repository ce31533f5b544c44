"""Regenerate the RAFT-Stereo parity fixtures from the official implementation.

    ./ws python tools/make_raft_reference.py --official PATH/TO/RAFT-Stereo

PATH is a clone of princeton-vl/RAFT-Stereo (its `core/` package is imported from there; the
official code never enters this repository). For each case of
`stereo_depth.raft.testing.PARITY_CASES` it builds the official model with the preset's
arguments, loads `seeded_state_dict` weights, runs `forward(left, right, iters,
test_mode=True)` on `seeded_pair` images (float 0..255, as official) and writes the official
upsampled output unchanged: 1x1xHxW float32, the x-flow, i.e. the NEGATIVE disparity, to
src/stereo_depth/test/data/raft/official_<preset>.npy.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import types

import numpy as np
import torch

from stereo_depth.raft.config import preset
from stereo_depth.raft.testing import PARITY_CASES, seeded_pair, seeded_state_dict

OUTPUT = Path(__file__).resolve().parent.parent / 'src' / 'stereo_depth' / 'test' / 'data' / 'raft'


def official_model(clone: Path, name: str) -> torch.nn.Module:
    sys.path.insert(0, str(clone))
    # core/update.py imports opt_einsum but never uses it; a stub spares installing it.
    sys.modules.setdefault('opt_einsum', types.SimpleNamespace(contract=None))
    from core.raft_stereo import RAFTStereo as OfficialRAFTStereo
    config = preset(name)
    args = argparse.Namespace(**{k: v for k, v in config.to_dict().items() if k != 'iters'},
                              corr_implementation='reg', mixed_precision=False)
    model = OfficialRAFTStereo(args)
    model.load_state_dict(seeded_state_dict(config), strict=True)
    return model.eval()


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--official', type=Path, required=True, help='clone of princeton-vl/RAFT-Stereo')
    parser.add_argument('--output', type=Path, default=OUTPUT, help=f'fixture folder (default {OUTPUT})')
    args = parser.parse_args()
    if not (args.official / 'core' / 'raft_stereo.py').is_file():
        parser.error(f'{args.official} has no core/raft_stereo.py; pass the root of a RAFT-Stereo clone')
    torch.set_num_threads(2)
    args.output.mkdir(parents=True, exist_ok=True)
    for name, (height, width, iters, seed) in PARITY_CASES.items():
        model = official_model(args.official, name)
        left, right = (torch.from_numpy(image).permute(2, 0, 1)[None].float()
                       for image in seeded_pair(height, width, seed))
        with torch.inference_mode():
            _, flow_up = model(left, right, iters=iters, test_mode=True)
        path = args.output / f'official_{name}.npy'
        np.save(path, flow_up.numpy().astype(np.float32))
        print(f'{path}: {tuple(flow_up.shape)}, x-flow range {flow_up.min():.3f} .. {flow_up.max():.3f}')


if __name__ == '__main__':
    main()

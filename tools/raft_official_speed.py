"""Our RAFT-Stereo against the official implementation, side by side: same weights, input and iterations.

    ./ws python tools/raft_official_speed.py --official PATH/TO/RAFT-Stereo [--size 640x400] [--iters 7] [--rounds 5]

PATH is a clone of princeton-vl/RAFT-Stereo (as for make_raft_reference.py; the official code
never enters this repository). Both run the shipped realtime weights on Middlebury's Motorcycle
resized to the size, padded as the official demo does, with the same torch thread count, one
call of each in turn (official, ours, official, ...) after a warm-up, so that other load on
the machine slows both alike. Prints the largest output difference and the median wall-clock
and process CPU seconds of each, and the speed-up.
"""
from __future__ import annotations

import argparse
import importlib
from pathlib import Path
import statistics
import sys
import time

import torch

from stereo_depth.benchmark import _pair
from stereo_depth.raft import load, RAFTStereoEstimator
from stereo_depth.raft.checkpoint import shipped_weights
from stereo_depth.raft.padding import Padding


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--official', type=Path, required=True, help='clone of princeton-vl/RAFT-Stereo')
    parser.add_argument('--size', default='640x400', help='WIDTHxHEIGHT of the pair')
    parser.add_argument('--iters', type=int, default=7)
    parser.add_argument('--rounds', type=int, default=5, help='timed calls of each (median)')
    parser.add_argument('--threads', type=int, default=2)
    args = parser.parse_args()
    width, height = (int(v) for v in args.size.split('x'))
    torch.set_num_threads(args.threads)
    left, right = _pair(width, height)
    model, _ = load(shipped_weights())
    sys.path.insert(0, str(Path(__file__).resolve().parent))  # the official model as make_raft_reference builds it
    official = importlib.import_module('make_raft_reference').official_model(args.official, 'realtime')
    official.load_state_dict(model.state_dict(), strict=True)
    ours = RAFTStereoEstimator(model, iters=args.iters, threads=args.threads)
    padding = Padding.for_size(height, width, min_width=model.config.min_width)

    def run_official(left, right):
        images = [padding.pad(torch.from_numpy(image).permute(2, 0, 1)[None].float()) for image in (left, right)]
        with torch.no_grad():
            _, flow_up = official(*images, iters=args.iters, test_mode=True)
        return -padding.crop(flow_up)[0, 0].numpy()

    runs = {'official': run_official, 'ours': ours}
    outputs = {name: run(left, right) for name, run in runs.items()}
    print(f"largest |ours - official|: {abs(outputs['ours'] - outputs['official']).max():.2e} px "
          f"(disparities {outputs['official'].min():.1f} .. {outputs['official'].max():.1f} px)")
    wall, cpu = ({name: [] for name in runs} for _ in range(2))
    for _ in range(args.rounds):
        for name, run in runs.items():
            started, cpu_started = time.perf_counter(), time.process_time()
            run(left, right)
            wall[name].append(time.perf_counter() - started)
            cpu[name].append(time.process_time() - cpu_started)
    for label, seconds in (('wall-clock', wall), ('process CPU', cpu)):
        median = {name: statistics.median(values) for name, values in seconds.items()}
        print(f"{label} median s: official {median['official']:.3f}, ours {median['ours']:.3f}: "
              f"x{median['official'] / median['ours']:.2f}")


if __name__ == '__main__':
    main()

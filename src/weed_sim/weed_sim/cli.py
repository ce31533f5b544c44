"""`sim`: render bags, datasets, a contact sheet, and the renderer benchmark.

Its commands:

    sim bags [--out bags] [--large [--seed S] [--frames N] [--only NAME ...]]
                                        the bundled test bags (or the full-size set)
    sim yolo --scenes N --out DIR [--first-scene K]   a YOLO detection dataset (split by scene)
    sim stereo --scenes N --out DIR [--mix things:0.7,weeds:0.3]
                                        a stereo training set (left, right, disparity)
    sim contact-sheet --out FILE.png    one plant per class under each lighting
    sim bench [--frames N]              stereo frames per second at 1280x800
"""
from __future__ import annotations

import argparse
from contextlib import nullcontext
import math
import multiprocessing
from pathlib import Path
import shutil
import sys
import time

import cv2
import numpy as np
from tqdm import tqdm

from weed_sim import export
from weed_sim.camera import StereoCamera
from weed_sim.imaging import Sensor
from weed_sim.plants import CLASS_NAMES
from weed_sim.render import StereoRenderer
from weed_sim.scene import generate_scene, LIGHTING_NAMES
from weed_sim.scene_seeds import dataset_scene, dataset_seeds, large_bag_seed, things_scene_seed
from weed_sim.sequences import board_sequence, conveyor_sequence, render_sequence, SequenceSpec, static_sequence
from weed_sim.things import render_things, render_things_star

DATASET_DESCRIPTION = 'weed_sim synthetic scenes (rendered, not photographed)'


def bundled_bags(scale: float) -> dict[str, SequenceSpec]:
    """The small bags committed in bags/: reduced resolution, few frames."""
    camera = StereoCamera().scaled(scale)
    return {
        'sim_static_300mm': static_sequence(300, camera, 0.30, frames=3, kind='mixed', lighting='overcast'),
        'sim_conveyor': conveyor_sequence(301, camera, speed=0.05, frames=6, switch_frame=3),
    }


def full_bags(scale: float = 1.0, frames: int | None = None, seed: int | None = None) -> dict[str, SequenceSpec]:
    """Table 9, 11 and 12 sequences, 1280x800 at scale 1: regenerate with `sim bags --large`.

    `frames` applies to every sequence (None: 10 for the static ones and the board, 30 for the conveyor,
    whose motion needs them; its target switch comes half-way). A smaller scale and fewer frames make a
    quick set of the same scenes (for smoke runs of the evaluation report). `seed` draws other scenes
    (None: the committed ones, `scene_seeds.large_bag_seed`).
    """
    camera = StereoCamera().scaled(scale)
    static_frames = frames or 10
    conveyor_frames = frames or 30
    specs = {f'sim_static_{mm}mm': static_sequence(large_bag_seed(400 + mm, seed), camera, mm / 1000,
                                                   frames=static_frames)
             for mm in (300, 500, 800)}
    specs['sim_board_300mm'] = board_sequence(large_bag_seed(500, seed), camera, 0.30, frames=static_frames)
    specs['sim_conveyor_50mm_s'] = conveyor_sequence(large_bag_seed(501, seed), camera, speed=0.05,
                                                     frames=conveyor_frames, switch_frame=conveyor_frames // 2)
    return specs


def command_bags(args: argparse.Namespace) -> None:
    if not args.large and (args.seed is not None or args.frames is not None):
        raise SystemExit('sim bags: error: --seed and --frames go with --large (the bundled bags are fixed)')
    specs = full_bags(args.scale or 1.0, args.frames, args.seed) if args.large else bundled_bags(args.scale or 0.25)
    if args.only:
        unknown = sorted(set(args.only) - set(specs))
        if unknown:
            raise SystemExit(f"sim bags: error: no sequence {', '.join(unknown)}; there are {', '.join(specs)}")
        specs = {name: spec for name, spec in specs.items() if name in args.only}
    for name, spec in specs.items():
        if (args.out / name / 'metadata.yaml').is_file():  # regenerating: replace the old bag
            shutil.rmtree(args.out / name)
        frames = tqdm(render_sequence(spec), total=spec.frames, desc=name, unit='frame')
        count = export.write_bag(args.out / name, frames, spec.camera, description=f'{DATASET_DESCRIPTION}: {name}')
        print(f'wrote {args.out / name} ({count} frames, {spec.camera.stereo.width}x{spec.camera.stereo.height})')


def parse_mix(text: str) -> float:
    """The things share of a `--mix` such as 'things:0.7,weeds:0.3' (shares summing to 1)."""
    shares = {}
    for part in text.split(','):
        name, _, share = part.partition(':')
        if name.strip() not in ('things', 'weeds'):
            raise argparse.ArgumentTypeError(f"--mix: '{name}' is neither things nor weeds")
        try:
            shares[name.strip()] = float(share)
        except ValueError:
            raise argparse.ArgumentTypeError(f"--mix: '{part}' is not NAME:SHARE") from None
    if any(v < 0 for v in shares.values()) or abs(sum(shares.values()) - 1.0) > 1e-6:
        raise argparse.ArgumentTypeError(f'--mix: the shares {shares} must be >= 0 and sum to 1')
    return shares.get('things', 0.0)


def is_things_scene(index: int, things_share: float) -> bool:
    """Scene `index` of a mixed stereo set is a things scene: spread evenly, the same scenes whatever the set's size."""
    return math.floor((index + 1) * things_share) > math.floor(index * things_share)


def write_things_scenes(out: Path, indices: list[int], width: int, height: int, workers: int) -> None:
    """Things scenes `indices` into a stereo export, rendered by `workers` processes (numpy only: no GL context)."""
    jobs = [(things_scene_seed(index), width, height) for index in indices]
    with multiprocessing.get_context('spawn').Pool(workers) if workers > 1 else nullcontext() as pool:
        frames = pool.imap(render_things_star, jobs) if pool else (render_things(*job) for job in jobs)
        for index, frame in tqdm(zip(indices, frames), total=len(jobs), desc='things scenes', unit='scene'):
            export.write_stereo_pair(out / export.split_of(index), f'things{index:05d}_f00', frame.left,
                                     frame.right, frame.disparity)


def command_dataset(args: argparse.Namespace) -> None:
    camera = StereoCamera().scaled(args.scale)
    renderer = StereoRenderer(camera)
    indices = range(args.first_scene, args.first_scene + args.scenes)
    things = [k for k in indices if args.command == 'stereo' and is_things_scene(k, getattr(args, 'mix', 0.0))]
    if things:
        write_things_scenes(args.out, things, camera.stereo.width, camera.stereo.height, args.workers)
    rendered = set(things)
    weeds = [k for k in indices if k not in rendered]
    for index in tqdm(weeds, desc=f'{args.command} set', unit='scene'):
        spec = dataset_scene(index, camera)
        for frame in render_sequence(spec, renderer=renderer):
            if args.command == 'yolo':
                export.write_yolo_frame(args.out, index, frame)
            else:
                export.write_stereo_frame(args.out, index, frame)
    if args.command == 'yolo':
        export.write_yolo_yaml(args.out, DATASET_DESCRIPTION, dataset_seeds(args.scenes, args.first_scene))
    print(f'wrote {args.scenes} scenes to {args.out}')


def command_contact_sheet(args: argparse.Namespace) -> None:
    camera = StereoCamera().scaled(0.5).at(0.3)
    renderer = StereoRenderer(camera)
    tile = 200
    sheet = np.full((tile * len(CLASS_NAMES) + 30, 110 + tile * len(LIGHTING_NAMES), 3), 255, np.uint8)
    for column, lighting in enumerate(LIGHTING_NAMES):
        cv2.putText(sheet, lighting, (110 + column * tile + 10, 22), cv2.FONT_HERSHEY_SIMPLEX, 0.6, (0, 0, 0), 1)
    for row, name in enumerate(tqdm(CLASS_NAMES, desc='contact sheet', unit='class')):
        cv2.putText(sheet, name.replace('_', ' ')[:14], (4, 30 + row * tile + tile // 2), cv2.FONT_HERSHEY_SIMPLEX,
                    0.42, (0, 0, 0), 1)
        for column, lighting in enumerate(LIGHTING_NAMES):
            scene = generate_scene(20_000 + row * 7 + column, camera, kind='single', lighting=lighting,
                                   classes=(row,))
            spec = SequenceSpec(scene, camera, 1, seed=row)
            frame = next(render_sequence(spec, renderer=renderer))
            weed = next((p for p in frame.truth.plants if p.is_weed), None)
            image = frame.left[..., ::-1]
            if weed is not None:  # crop a square around the weed
                x0, y0, x1, y1 = weed.box
                side = max(x1 - x0, y1 - y0, 80) + 20
                cx, cy = (x0 + x1) // 2, (y0 + y1) // 2
                left = np.clip(cx - side // 2, 0, camera.stereo.width - side)
                top = np.clip(cy - side // 2, 0, camera.stereo.height - side)
                image = image[max(top, 0):top + side, max(left, 0):left + side]
            sheet[30 + row * tile:30 + (row + 1) * tile, 110 + column * tile:110 + (column + 1) * tile] = \
                cv2.resize(np.ascontiguousarray(image), (tile, tile), interpolation=cv2.INTER_AREA)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    cv2.imwrite(str(args.out), sheet)
    print(f'wrote {args.out}')


def command_bench(args: argparse.Namespace) -> None:
    camera = StereoCamera()
    renderer = StereoRenderer(camera)
    specs = [dataset_scene(i, camera) for i in range(args.frames)]
    next(render_sequence(specs[0], renderer=renderer))  # warm-up: shader compilation
    started = time.perf_counter()
    triangles = 0
    for spec in specs:
        next(render_sequence(spec, renderer=renderer, sensor=Sensor()))
        triangles += spec.scene.triangle_count
    elapsed = time.perf_counter() - started
    print(f'{args.frames} stereo frames at {camera.stereo.width}x{camera.stereo.height} '
          '(render both views, shadows where sunny, '
          f'sensor model, ground truth; scene generation excluded): {args.frames / elapsed:.2f} frames/s, '
          f'{elapsed / args.frames * 1000:.0f} ms per frame, {triangles / args.frames / 1000:.0f}k triangles per scene')


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='sim', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    commands = parser.add_subparsers(dest='command', required=True)
    bags = commands.add_parser('bags', help='render the bundled bags (or --large: the full-size set)')
    bags.add_argument('--out', type=Path, default=Path('bags'))
    bags.add_argument('--large', action='store_true', help='1280x800, 10-30 frames per sequence (hundreds of MB)')
    bags.add_argument('--scale', type=float, default=None,
                      help='resolution factor (default: 0.25 for the bundled bags, 1 with --large)')
    bags.add_argument('--frames', type=int, default=None,
                      help='with --large: frames of every sequence (default 10 each, the conveyor 30)')
    bags.add_argument('--seed', type=int, default=None,
                      help='with --large: draw the scenes from this seed, so that a benchmark runs on scenes '
                           'nobody tuned on (default: the committed scenes)')
    bags.add_argument('--only', nargs='+', metavar='NAME', default=None,
                      help='write only these sequences (e.g. sim_conveyor_50mm_s)')
    for name in ('yolo', 'stereo'):
        dataset = commands.add_parser(name, help=f'render a {name} dataset')
        if name == 'stereo':
            dataset.add_argument('--mix', type=parse_mix, default=0.0, metavar='things:A,weeds:B',
                                 help='shares of random textured things (weed_sim.things, for learned stereo to '
                                      'generalise) and weed scenes (default: weeds alone)')
            dataset.add_argument('--workers', type=int, default=1,
                                 help='processes rendering the things scenes (the weed scenes render in one)')
        dataset.add_argument('--scenes', type=int, required=True)
        dataset.add_argument('--out', type=Path, required=True)
        dataset.add_argument('--scale', type=float, default=0.5, help='resolution factor (1 = 1280x800)')
        dataset.add_argument('--first-scene', type=int, default=0,
                             help='index of the first scene (scene seeds from 10000 + this): a set that shares no '
                                  'scene with one of the scenes before it')
    sheet = commands.add_parser('contact-sheet', help='one plant per class under each lighting condition')
    sheet.add_argument('--out', type=Path, default=Path('output/contact_sheet.png'))
    bench = commands.add_parser('bench', help='measure stereo frames per second at 1280x800')
    bench.add_argument('--frames', type=int, default=10)
    args = parser.parse_args(argv)
    handlers = {'bags': command_bags, 'yolo': command_dataset, 'stereo': command_dataset,
                'contact-sheet': command_contact_sheet, 'bench': command_bench}
    handlers[args.command](args)
    return 0


def entry_point() -> None:
    sys.exit(main())

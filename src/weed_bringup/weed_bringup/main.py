"""The main job: replay a bag through the weedbot graph and show what came out.

With no arguments it replays the bundled bag; `--live` runs the same graph on the
OAK-D-SR camera instead (until Ctrl-C); `--view` adds the live view (an annotated image topic and
a Foxglove bridge). Each node runs in its own process under the
graph runner; the output folder gets the recorded bag of every topic, annotated images
and a summary.
"""
from __future__ import annotations

import argparse
from pathlib import Path
import sys
import time

from weed_bag.errors import BagError
from weed_bag.reader import BagReader
from weed_bringup.pipeline import DEFAULT_BAG, pipeline_graph, PipelineOptions, workspace_root
from weed_graph.config import GraphConfigError
from weed_graph.supervisor import GraphRunner


def weed_lines(recorded: BagReader, annotated: Path) -> list[str]:
    """What the pipeline found and did: target arrays, targets, laser shots, pictures."""
    from rclpy.serialization import deserialize_message

    from weed_msgs.msg import LaserState, WeedTargetArray

    arrays = [deserialize_message(m.data, WeedTargetArray) for m in recorded.messages(['/weeds/targets'])] \
        if '/weeds/targets' in recorded.topics else []
    states = [deserialize_message(m.data, LaserState) for m in recorded.messages(['/laser/state'])] \
        if '/laser/state' in recorded.topics else []
    shots = sum(1 for before, after in zip(states, states[1:]) if after.firing and not before.firing)
    tracks = {t.track_id for a in arrays for t in a.targets}
    pictures = sorted(annotated.glob('*.png')) if annotated.is_dir() else []
    return [
        f'- weed target arrays: {len(arrays)} (targets per frame: '
        f"{', '.join(str(len(a.targets)) for a in arrays) or 'none'}; {len(tracks)} tracks)",
        f'- laser: {shots} shot(s) seen on /laser/state; laser '
        f"{'on' if states and states[-1].firing else 'off'} at the end",
        f'- annotated images: {len(pictures)} in `{annotated}`',
    ]


def summarise(input_bag: BagReader | None, output_bag: Path, elapsed_s: float) -> str:
    recorded = BagReader(output_bag)
    source = (f'- input bag: `{input_bag.path}` ({input_bag.metadata.message_count} messages, '
              f'{input_bag.metadata.duration_ns / 1e9:.2f} s)') if input_bag else '- input: the live camera'
    lines = [
        '# weedbot replay summary' if input_bag else '# weedbot live run summary',
        '',
        source,
        f'- output bag: `{output_bag}` ({recorded.metadata.message_count} messages)',
        f'- wall time: {elapsed_s:.1f} s',
        *weed_lines(recorded, output_bag.parent / 'annotated'),
        '',
        '| topic | type | played | recorded |',
        '| --- | --- | ---: | ---: |',
    ]
    played_topics = input_bag.topics if input_bag else {}
    for name in sorted(set(played_topics) | set(recorded.topics)):
        played = played_topics[name].message_count if name in played_topics else 0
        out = recorded.topics.get(name)
        type_name = (out or played_topics.get(name)).type
        lines.append(f'| {name} | {type_name} | {played} | {out.message_count if out else 0} |')
    return '\n'.join(lines) + '\n'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='main', description=__doc__)
    source = parser.add_mutually_exclusive_group()
    source.add_argument('--bag', default=None, help=f'bag to replay (default: the bundled {DEFAULT_BAG})')
    source.add_argument('--live', action='store_true',
                        help='the OAK-D-SR camera instead of a bag, until Ctrl-C (stamps on the wall clock, '
                             'image subscribers keep only the newest frame)')
    parser.add_argument('--output', default=None, help='output folder (default: output/<replay|live>-<time>)')
    parser.add_argument('--rate', type=float, default=1.0, help='playback speed factor')
    parser.add_argument('--backend', choices=('sgbm', 'raft'), default='sgbm', help='disparity backend')
    parser.add_argument('--detector-weights', default='', metavar='WEIGHTS',
                        help="the detector's weights: sim (the default: simulated beds), sesame (real sesame-field "
                             'photos, crop and weed) or a checkpoint file (weed_detector README)')
    parser.add_argument('--view', action='store_true',
                        help='also the live view: view/annotated and a Foxglove bridge on ws://127.0.0.1:8765 '
                             '(open src/weed_bringup/config/foxglove_layout.json in Foxglove)')
    parser.add_argument('--record-images', action='store_true',
                        help='with --live: record the images and disparities whole (a pass to replay later), not '
                             'their headers alone; compressing them takes CPU from the pipeline')
    parser.add_argument('--laser-port', default=None,
                        help='serial port of a real laser unit (default: the simulated unit); its driver starts '
                             'inactive: activate and arm it yourself (see the laser driver section of the README)')
    args = parser.parse_args(argv)

    root = workspace_root()
    kind = 'live' if args.live else 'replay'
    output = Path(args.output) if args.output else root / 'output' / time.strftime(f'{kind}-%Y%m%d-%H%M%S')
    input_bag = None
    if not args.live:
        try:
            input_bag = BagReader(Path(args.bag) if args.bag else root / DEFAULT_BAG)
        except BagError as exc:
            print(f'main: error: {exc}', file=sys.stderr)
            return 1
    output.mkdir(parents=True, exist_ok=True)
    options = PipelineOptions(output=output, bag=input_bag.path if input_bag else None, rate=args.rate,
                              backend=args.backend, detector_weights=args.detector_weights,
                              lossless=not args.live, laser_port=args.laser_port, view=args.view,
                              record_images=not args.live or args.record_images)
    try:
        graph = pipeline_graph(options)
    except GraphConfigError as exc:
        print(f'main: error: {exc}', file=sys.stderr)
        return 2
    started = time.monotonic()
    status = GraphRunner(graph).run()
    if not (output / 'bag' / 'metadata.yaml').is_file():
        print(f'main: nothing was recorded (graph status {status})', file=sys.stderr)
        return status or 1
    summary = summarise(input_bag, output / 'bag', time.monotonic() - started)
    (output / 'summary.md').write_text(summary)
    print(summary)
    print(f'output written to {output}')
    return status


def entry_point() -> None:
    sys.exit(main())

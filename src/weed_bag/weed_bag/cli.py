"""`bag record | play | info`: the parts of `ros2 bag` weedbot needs (ros2cli is not on PyPI).

Exit status: 0 done, 1 error (one line says why), 3 `play --skip-unreadable` played the bag but skipped
part of it (one line each says what).
"""
from __future__ import annotations

import argparse
import signal
import sys
import threading

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.signals import SignalHandlerOptions

from weed_bag.errors import BagError
from weed_bag.player import BagPlayer, PlayOptions
from weed_bag.reader import BagReader
from weed_bag.recorder import BagRecorder, RecordOptions
from weed_bag.writer import COMPRESSIONS
from weed_common.memory import keep_freed_memory
from weed_common.node_main import split_ros_args

EXIT_PLAYED_WITH_SKIPS = 3


def _pairs(pairs: list[str], option: str = '--remap', form: str = 'FROM:=TO') -> dict[str, str]:
    result = {}
    for pair in pairs:
        source, sep, target = pair.partition(':=')
        if not sep or not source or not target:
            raise BagError(f"{option} takes {form}, got '{pair}'")
        result[source] = target
    return result


def _expected(pairs: list[str]) -> dict[str, int]:
    counts = _pairs(pairs, '--expect-subscribers', 'TOPIC:=N')
    if not all(count.isdigit() for count in counts.values()):
        raise BagError(f'--expect-subscribers takes TOPIC:=N with N a whole number, got {pairs}')
    return {topic: int(count) for topic, count in counts.items()}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog='bag', description=__doc__)
    commands = parser.add_subparsers(dest='command', required=True)

    record = commands.add_parser('record', help='record topics into a new bag directory',
                                 description='Subscribe to topics as serialized messages and write a '
                                             'rosbag2 MCAP bag. Ctrl-C finishes the bag.')
    record.add_argument('topics', nargs='*', help='topic names to record')
    record.add_argument('-o', '--output', required=True, help='bag directory to create')
    record.add_argument('-e', '--regex', default='', help='also record topics matching this regular expression')
    record.add_argument('-a', '--all', action='store_true', help='record every topic (but /rosout, /parameter_events)')
    record.add_argument('-x', '--exclude', default='', help='skip topics matching this regular expression')
    record.add_argument('--headers-only', default='', metavar='REGEX',
                        help='record the messages of topics matching this regular expression as their '
                             'std_msgs/Header alone (stamp and frame id, at their receipt times): timing '
                             'without the payload; topics whose type has no header are recorded whole')
    record.add_argument('--compression', choices=sorted(COMPRESSIONS), default='zstd',
                        help='MCAP chunk compression (default zstd)')
    record.add_argument('-b', '--max-bag-size', type=int, default=0, help='split files at this many bytes (0: never)')
    record.add_argument('-d', '--max-bag-duration', type=float, default=0.0,
                        help='split files after this many seconds (0: never)')
    record.add_argument('--no-progress', action='store_true', help='no progress display')

    play = commands.add_parser('play', help='publish a bag with its recorded timing',
                               description='Publish the stored serialized messages of a bag.')
    play.add_argument('bag', help='bag directory (or a single .mcap file)')
    play.add_argument('-r', '--rate', type=float, default=1.0, help='playback speed factor (default 1)')
    play.add_argument('-l', '--loop', action='store_true', help='play again from the start when done')
    play.add_argument('--passes', type=int, default=0, metavar='N',
                      help='with --loop: stop after N passes of the bag (default 0: when stopped)')
    play.add_argument('--restamp', action='store_true',
                      help='with --loop: play each pass one pass later in time (header stamps and /clock shifted by '
                           "the bag's length and one frame interval), so that nodes which pair or order frames by "
                           'stamp take the looped bag for one long recording')
    play.add_argument('--restamp-now', action='store_true',
                      help='stamp each frame with the wall-clock time it is played, as a camera does (no /clock): '
                           'the graph runs on the wall clock; with --loop every pass is new frames')
    play.add_argument('--preload', action='store_true',
                      help='read the played messages into memory before playing (no reading or decompressing '
                           'while playing, every pass of a loop): a bag that fits in memory')
    play.add_argument('--start-offset', type=float, default=0.0, help='skip this many seconds of the bag')
    play.add_argument('--duration', type=float, default=0.0, help='play only this many seconds (0: all)')
    play.add_argument('--topics', nargs='+', default=[], help='play only these topics')
    play.add_argument('--remap', nargs='+', default=[], metavar='FROM:=TO', help='publish a topic under another name')
    play.add_argument('--start-paused', action='store_true', help='wait for ~/resume (std_srvs/Trigger) first')
    play.add_argument('--clock', type=float, default=0.0, metavar='HZ', help='publish /clock at this rate')
    play.add_argument('--wait-for-subscribers', type=float, default=0.0, metavar='SECONDS',
                      help='wait up to this long until every topic has a subscriber (and no more join for 0.5 s)')
    play.add_argument('--expect-subscribers', nargs='+', action='extend', default=[], metavar='TOPIC:=N',
                      help='with --wait-for-subscribers: wait for N subscribers on TOPIC, named as published '
                           '(after --remap; default 1); given again, it adds to the list, a topic named '
                           'again takes its last count')
    play.add_argument('--delay', type=float, default=0.0, help='sleep this many seconds before playing')
    play.add_argument('--hold', type=float, default=0.0, help='stay this many seconds after the last message '
                      '(when the graph ends with the player, its last frames get through)')
    play.add_argument('--hold-until', default=None, metavar='AWAITED:=PLAYED',
                      help='end --hold early once topic AWAITED has published a message stamped with the last '
                           'stamp played on topic PLAYED (e.g. /weeds/targets:=/stereo/left/image_rect: the '
                           "graph's output of the last frame is out); --hold is then the longest wait")
    play.add_argument('--hold-grace', type=float, default=0.0, metavar='SECONDS',
                      help='with --hold-until: stay this long more once the awaited output is out')
    play.add_argument('--skip-unreadable', action='store_true',
                      help='play what can be read instead of refusing the bag: of a truncated .mcap file the '
                           'messages before the damage, and every topic but those of unknown message types; '
                           f'one line says what each skip loses, and the exit status is {EXIT_PLAYED_WITH_SKIPS}')
    play.add_argument('--no-progress', action='store_true', help='no progress display')

    info = commands.add_parser('info', help='summarise a bag')
    info.add_argument('bag', help='bag directory (or a single .mcap file)')
    return parser


def print_info(reader: BagReader) -> None:
    meta = reader.metadata
    print(f'Files:        {", ".join(f.path for f in meta.files)}')
    print(f'Storage:      {meta.storage_identifier} (metadata version {meta.version})')
    print(f'Duration:     {meta.duration_ns / 1e9:.3f} s')
    print(f'Start:        {meta.starting_time_ns / 1e9:.9f}')
    print(f'Messages:     {meta.message_count}')
    print('Topics:')
    for topic in sorted(reader.topics.values(), key=lambda t: t.name):
        print(f'  {topic.name} | {topic.type} | {topic.message_count} msgs | {topic.serialization_format}')


def _spin_until_done(node, work) -> int:
    """Spin `node` in a thread while `work()` runs in this one (the player)."""
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    spinner = threading.Thread(target=executor.spin, daemon=True)
    spinner.start()
    try:
        return work()
    finally:
        executor.shutdown(timeout_sec=1.0)
        spinner.join(timeout=2.0)


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv if argv is None else argv
    own_args, ros_args = split_ros_args(argv)
    args = build_parser().parse_args(own_args)
    node = None
    try:
        if args.command == 'info':
            print_info(BagReader(args.bag))
            return 0
        keep_freed_memory()   # a player and a recorder move images: see weed_common.memory
        if args.command == 'record':
            rclpy.init(args=ros_args)
            node = BagRecorder(RecordOptions(
                output=args.output, topics=args.topics, regex=args.regex, all_topics=args.all,
                exclude=args.exclude, headers_only=args.headers_only, compression=args.compression,
                max_bag_size=args.max_bag_size,
                max_bag_duration_s=args.max_bag_duration, progress=not args.no_progress))
            rclpy.spin(node)
        else:
            # The player stops itself on Ctrl-C/SIGTERM: its main thread is busy playing, not spinning.
            rclpy.init(args=ros_args, signal_handler_options=SignalHandlerOptions.NO)
            node = BagPlayer(PlayOptions(
                bag=args.bag, rate=args.rate, loop=args.loop, passes=args.passes, restamp=args.restamp,
                restamp_now=args.restamp_now, preload=args.preload,
                start_offset_s=args.start_offset, duration_s=args.duration, topics=args.topics,
                remap=_pairs(args.remap),
                start_paused=args.start_paused, clock_hz=args.clock,
                wait_for_subscribers_s=args.wait_for_subscribers, delay_s=args.delay,
                expect_subscribers=_expected(args.expect_subscribers), hold_s=args.hold,
                hold_until=next(iter(_pairs([args.hold_until], '--hold-until', 'AWAITED:=PLAYED').items()))
                if args.hold_until else None, hold_grace_s=args.hold_grace,
                skip_unreadable=args.skip_unreadable, progress=not args.no_progress))
            for line in node.skipped:
                print(f'[bag_player] skipped: {line}', file=sys.stderr, flush=True)
            for signum in (signal.SIGINT, signal.SIGTERM):
                signal.signal(signum, lambda *_: node.request_stop())
            count = _spin_until_done(node, node.play)
            print(f'[bag_player] published {count} messages from {args.bag}', file=sys.stderr, flush=True)
            return EXIT_PLAYED_WITH_SKIPS if node.skipped else 0
        return 0
    except (KeyboardInterrupt, ExternalShutdownException):
        return 0
    except (BagError, ValueError) as exc:
        print(f'bag {args.command}: error: {exc}', file=sys.stderr, flush=True)
        return 1
    except Exception:
        if rclpy.ok():
            raise
        return 0  # Ctrl-C while creating or destroying ROS entities: a clean stop, not a crash
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()


def entry_point() -> None:
    sys.exit(main())

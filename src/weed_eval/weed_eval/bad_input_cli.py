"""bad-input: replay bags of bad input among good frames through the graph, and print what it made of them.

    ./ws run weed_eval bad-input [--bag bags/sim_static_300mm] [--output DIR]
        [--graphs camera downstream player] [--timeout S] [--verbose]

For each graph (see weed_eval.bad_input) it writes a clean bag (the good frames alone) and a bad one
(the good frames with the bad cases between them), replays both through the graph, each node its own
process under the graph runner, and holds the bad run against the clean one: per case, whether the
nodes meant to drop it counted it on /diagnostics and what came out at its stamp; per run, whether
every node ran to the end without a restart, whether each good frame's /weeds/targets is the clean
run's, and whether the recorder's bag holds everything it received. The player graph plays a truncated
copy and a bag with an unknown type (`bag play --skip-unreadable`) into a recorder.

Writes DIR/bags/ (every bag tried), DIR/runs/<run>/ (its recorded bag and graph.log) and DIR/summary.md,
the table it prints. Exit status: 0 when every case was handled as it should be, 1 when one was not, 2
for a bag it cannot use.
"""
from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path
import sys
import threading
import time

from weed_bag.errors import BagError
from weed_bringup.pipeline import (DEFAULT_BAG, LASER_DRIVER, LASER_SIMULATOR, pipeline_graph, PipelineOptions,
                                   PLAYER as PLAYER_NODE, RECORDER, workspace_root)
from weed_eval.bad_input import (CAMERA, CAMERA_CASES, CAMERA_TOPICS, DETECTIONS, DISPARITY, DOWNSTREAM,
                                 DOWNSTREAM_CASES, DOWNSTREAM_TOPICS, Frame, GRAPHS, judge_player, judge_replay, LEFT,
                                 LEFT_INFO, load_frames, PLAYER, PLAYER_CASES, Run, RunReport, summary_markdown,
                                 write_bag, write_truncated_copy, write_unknown_type_bag)
from weed_graph.config import GraphConfig
from weed_graph.supervisor import GraphRunner

# Generous: a loaded 2-core machine (other jobs beside this one) slows every node; one graph run here took
# 5-30 s. The player's own --hold (60 s) already ends a replay whose last frame never comes out.
RUN_TIMEOUT_S = 300.0
DOWNSTREAM_NODES = (PLAYER_NODE, 'wls_refiner', 'localizer', LASER_SIMULATOR, LASER_DRIVER, RECORDER)
# The downstream player waits for these before it plays (the WLS refiner compiles its solver first; the
# recorder subscribes to everything at once): WLS refiner, localizer and recorder.
DOWNSTREAM_SUBSCRIBERS = {LEFT: 3, LEFT_INFO: 2, DISPARITY: 2, DETECTIONS: 3}


def without_option(arguments: Sequence[str], option: str) -> list[str]:
    """`arguments` without `option` and the values that follow it (up to the next option)."""
    kept, skipping = [], False
    for argument in arguments:
        if argument.startswith('--'):
            skipping = argument == option
        if not skipping:
            kept.append(argument)
    return kept


def camera_graph(bag: Path, output: Path) -> GraphConfig:
    """The main command's replay graph, unchanged.

    Player, frame gate, detector, disparity, WLS, localizer, laser, report, monitor, recorder.
    """
    return pipeline_graph(PipelineOptions(output=output, bag=bag))


def downstream_graph(bag: Path, output: Path) -> GraphConfig:
    """The replay graph's WLS refiner, localizer and laser driver, fed straight from the bag.

    Its topics play under their own names (no frame gate), and the player waits for their subscribers.
    """
    graph = pipeline_graph(PipelineOptions(output=output, bag=bag))
    graph.nodes = [node for node in graph.nodes if node.name in DOWNSTREAM_NODES]
    player = graph.node(PLAYER_NODE)
    played_as_recorded = without_option(without_option(player.arguments, '--remap'), '--expect-subscribers')
    player.arguments = [*played_as_recorded, '--expect-subscribers',
                        *(f'{topic}:={count}' for topic, count in DOWNSTREAM_SUBSCRIBERS.items())]
    return graph


def player_graph(bag: Path, output: Path) -> GraphConfig:
    """The bag player on a damaged bag, playing what it can, into the replay graph's recorder."""
    graph = pipeline_graph(PipelineOptions(output=output, bag=bag))
    graph.nodes = [node for node in graph.nodes if node.name in (PLAYER_NODE, RECORDER)]
    graph.node(PLAYER_NODE).arguments = ['play', str(bag), '--skip-unreadable', '--wait-for-subscribers', '30',
                                         '--no-progress']
    return graph


def run_graph(name: str, graph: GraphConfig, output: Path, timeout_s: float,
              echo: Callable[[str], None] | None = None) -> Run:
    """Run `graph` to its end (or `timeout_s`), keeping its log in output/graph.log."""
    lines: list[str] = []

    def collect(line: str) -> None:
        lines.append(line)
        if echo is not None:
            echo(line)

    runner = GraphRunner(graph, out=collect)
    timed_out = threading.Event()

    def stop() -> None:
        timed_out.set()
        collect(f'[bad-input] {name}: timed out after {timeout_s:.0f} s; stopping the graph')
        runner.request_stop()

    watchdog = threading.Timer(timeout_s, stop)
    watchdog.start()
    try:
        status = runner.run()
    finally:
        watchdog.cancel()
    (output / 'graph.log').write_text('\n'.join(lines) + '\n')
    return Run(name, status, lines, output / 'bag', timed_out.is_set())


class BadInputRun:
    """The bags and runs of one `bad-input` call, in an output folder."""

    def __init__(self, source: Path, output: Path, *, timeout_s: float = RUN_TIMEOUT_S,
                 echo: Callable[[str], None] | None = None, say: Callable[[str], None] = print) -> None:
        self.source, self.output, self.timeout_s, self.echo, self.say = source, output, timeout_s, echo, say
        self.frames: list[Frame] = load_frames(source)
        self.bags = output / 'bags'

    def run(self, name: str, make_graph: Callable[[Path, Path], GraphConfig], bag: Path) -> Run:
        folder = self.output / 'runs' / name
        folder.mkdir(parents=True, exist_ok=True)
        started = time.monotonic()
        result = run_graph(name, make_graph(bag, folder), folder, self.timeout_s, self.echo)
        self.say(f'bad-input: {name}: graph status {result.status} after {time.monotonic() - started:.0f} s')
        return result

    def replay(self, graph: str, cases, topics: Sequence[str],
               make_graph: Callable[[Path, Path], GraphConfig]) -> RunReport:
        write_bag(self.source, self.frames, (), topics, self.bags / f'{graph}_clean')
        placed = write_bag(self.source, self.frames, cases, topics, self.bags / f'{graph}_bad')
        clean = self.run(f'{graph}_clean', make_graph, self.bags / f'{graph}_clean')
        bad = self.run(f'{graph}_bad', make_graph, self.bags / f'{graph}_bad')
        return judge_replay(graph, self.frames, placed, bad, clean)

    def camera(self) -> RunReport:
        return self.replay(CAMERA, CAMERA_CASES, CAMERA_TOPICS, camera_graph)

    def downstream(self) -> RunReport:
        return self.replay(DOWNSTREAM, DOWNSTREAM_CASES, DOWNSTREAM_TOPICS, downstream_graph)

    def player(self) -> list[RunReport]:
        truncated, unknown = (self.bags / case.name for case in PLAYER_CASES)
        # Both hold the good frames' camera bag: the copy that was cut is what both must play of it.
        complete = write_truncated_copy(self.source, self.frames, truncated)
        write_unknown_type_bag(self.source, self.frames, unknown)
        return [judge_player(case, bag, complete, self.run(case.name, player_graph, bag))
                for case, bag in zip(PLAYER_CASES, (truncated, unknown))]

    def reports(self, graphs: Sequence[str] = GRAPHS) -> list[RunReport]:
        reports = []
        if CAMERA in graphs:
            reports.append(self.camera())
        if DOWNSTREAM in graphs:
            reports.append(self.downstream())
        if PLAYER in graphs:
            reports += self.player()
        return reports


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(prog='bad-input', description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument('--bag', default=None, help=f'a simulated bag with ground truth (default: {DEFAULT_BAG})')
    parser.add_argument('--output', default=None, help='output folder (default: output/bad-input-<time>)')
    parser.add_argument('--graphs', nargs='+', choices=GRAPHS, default=list(GRAPHS), help='which graphs to try')
    parser.add_argument('--timeout', type=float, default=RUN_TIMEOUT_S, help='longest run of one graph (s)')
    parser.add_argument('--verbose', action='store_true', help="print every node's log lines as they come")
    args = parser.parse_args(argv)
    root = workspace_root()
    output = Path(args.output) if args.output else root / 'output' / time.strftime('bad-input-%Y%m%d-%H%M%S')
    try:
        session = BadInputRun(Path(args.bag) if args.bag else root / DEFAULT_BAG, output, timeout_s=args.timeout,
                              echo=print if args.verbose else None)
        reports = session.reports(args.graphs)
    except (BagError, ValueError) as exc:
        print(f'bad-input: error: {exc}', file=sys.stderr)
        return 2
    summary = summary_markdown(reports)
    (output / 'summary.md').write_text(summary)
    print(summary)
    print(f'output written to {output}')
    return 0 if all(report.ok for report in reports) else 1


def entry_point() -> None:
    sys.exit(main())

"""`graph FILE.yaml`: start a weedbot node graph, each node its own process."""
from __future__ import annotations

import argparse
import shlex
import sys

from weed_graph.config import GraphConfigError, load_graph
from weed_graph.supervisor import GraphRunner


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog='graph', description='Start the nodes of a graph file, restart the ones that die, '
                                  'and stop them all in order on Ctrl-C or SIGTERM.')
    parser.add_argument('graph', help='graph YAML file (see weed_graph/config.py for the keys)')
    parser.add_argument('--check', action='store_true', help='validate the file and print each command, start nothing')
    args = parser.parse_args(argv)
    try:
        graph = load_graph(args.graph)
    except GraphConfigError as exc:
        print(f'graph: error: {exc}', file=sys.stderr)
        return 2
    if args.check:
        for node in graph.nodes:
            print(f'{node.name}: {shlex.join(node.command())}')
        return 0
    return GraphRunner(graph).run()


def entry_point() -> None:
    sys.exit(main())

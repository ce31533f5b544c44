"""A `main()` for weedbot nodes that starts and stops them cleanly.

Ctrl-C and SIGTERM (what the graph runner sends) end the spin; the node's
`destroy_node()` then runs, which is where nodes close files and make hardware safe.
A node that cannot start (bad parameter, missing device) logs one clear line and
exits non-zero, so the graph runner and the user both see why.
"""
from __future__ import annotations

from collections.abc import Callable, Sequence
import sys

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor, SingleThreadedExecutor
from rclpy.node import Node

from weed_common.memory import keep_freed_memory

EXIT_START_FAILED = 2


class StartupError(RuntimeError):
    """A node could not start; the message says why and what to do."""


def split_ros_args(argv: Sequence[str]) -> tuple[list[str], list[str]]:
    """Split a command line into the program's own arguments and the ROS ones.

    Only what follows `--ros-args` is ROS's; a program's own FROM:=TO arguments (a
    bag player's remaps) must not be read by rcl as deprecated global remaps.
    """
    argv = list(argv)
    if '--ros-args' not in argv:
        return argv[1:], argv[:1]
    index = argv.index('--ros-args')
    return argv[1:index], [argv[0], *argv[index:]]


def run_node(
    make_node: Callable[[], Node],
    args: Sequence[str] | None = None,
    *,
    threads: int = 1,
) -> int:
    """Create the node, spin it until shutdown, destroy it; return the exit status."""
    keep_freed_memory()   # images: see weed_common.memory
    rclpy.init(args=args)
    node: Node | None = None
    status = 0
    try:
        node = make_node()
        executor = MultiThreadedExecutor(num_threads=threads) if threads > 1 else SingleThreadedExecutor()
        executor.add_node(node)
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except StartupError as exc:
        name = node.get_name() if node is not None else getattr(make_node, '__name__', 'node')
        print(f'[{name}] error: {exc}', file=sys.stderr, flush=True)
        status = EXIT_START_FAILED
    except Exception:
        if rclpy.ok():
            raise
        # Ctrl-C while the node was creating its entities: a clean stop, not a crash.
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
    return status


def main_for(make_node: Callable[[], Node], *, threads: int = 1) -> Callable[[], None]:
    """Build a console-script entry point for a node class."""

    def main() -> None:
        sys.exit(run_node(make_node, sys.argv, threads=threads))

    return main

"""Run a graph: one OS process per node, prefixed logs, restarts with back-off, ordered stop.

Each node runs in its own session, so a terminal's Ctrl-C reaches only the runner,
which then stops the nodes in `shutdown_order` (the laser driver first, so the laser
is safe before anything it depends on goes away) and waits for every one of them.
Children also get SIGTERM from the kernel if the runner itself is killed.
"""
from __future__ import annotations

from collections.abc import Callable
import ctypes
from itertools import groupby
import os
import signal
import subprocess
import threading
import time

from weed_graph.config import GraphConfig, NodeSpec

_PR_SET_PDEATHSIG = 1


def _die_with_parent() -> None:
    ctypes.CDLL('libc.so.6', use_errno=True).prctl(_PR_SET_PDEATHSIG, signal.SIGTERM)


def describe_exit(returncode: int) -> str:
    if returncode < 0:
        try:
            return f'killed by {signal.Signals(-returncode).name}'
        except ValueError:
            return f'killed by signal {-returncode}'
    return f'exited with status {returncode}'


class _Child:
    """One node's process and its restart bookkeeping."""

    def __init__(self, spec: NodeSpec) -> None:
        self.spec = spec
        self.process: subprocess.Popen | None = None
        self.restarts = 0
        self.restart_at: float | None = None
        self.finished = False
        self.log_thread: threading.Thread | None = None


class GraphRunner:
    """Starts a GraphConfig's nodes and supervises them until stopped."""

    def __init__(self, graph: GraphConfig, *, out: Callable[[str], None] | None = None) -> None:
        self.graph = graph
        self._out = out or (lambda line: print(line, flush=True))
        self._children = [_Child(spec) for spec in graph.nodes]
        self._stop = threading.Event()
        self._exit_status = 0
        self._name_width = max(len(spec.name) for spec in graph.nodes)
        self._print_lock = threading.Lock()

    # --- output ---------------------------------------------------------------------
    def _say(self, text: str) -> None:
        self._emit('graph', text)

    def _emit(self, name: str, text: str) -> None:
        with self._print_lock:
            self._out(f'[{name.ljust(self._name_width)}] {text}')

    def _pump(self, child: _Child, stream) -> None:
        for raw in iter(stream.readline, b''):
            self._emit(child.spec.name, raw.decode(errors='replace').rstrip('\n'))
        stream.close()

    # --- processes --------------------------------------------------------------------
    def _start(self, child: _Child) -> None:
        spec = child.spec
        env = {**os.environ, 'PYTHONUNBUFFERED': '1', 'RCUTILS_COLORIZED_OUTPUT': '0', **spec.env}
        child.process = subprocess.Popen(
            spec.command(restart=child.restarts > 0), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT, env=env, start_new_session=True, preexec_fn=_die_with_parent)
        child.restart_at = None
        child.log_thread = threading.Thread(target=self._pump, args=(child, child.process.stdout), daemon=True)
        child.log_thread.start()
        self._say(f'started {spec.name} (pid {child.process.pid}): {spec.package}/{spec.executable}')

    def _on_exit(self, child: _Child, returncode: int) -> None:
        spec = child.spec
        if child.log_thread is not None:
            child.log_thread.join(timeout=2.0)
        reason = describe_exit(returncode)
        if spec.on_exit == 'ignore':
            self._say(f'{spec.name} {reason}')
            child.finished = True
        elif spec.on_exit == 'shutdown':
            self._say(f'{spec.name} {reason}; stopping the graph (on_exit: shutdown)')
            child.finished = True
            self._exit_status = returncode if returncode > 0 else 0 if returncode == 0 else 1
            self._stop.set()
        elif child.restarts < spec.max_restarts:
            delay = min(spec.restart_delay * 2 ** child.restarts, spec.restart_delay_max)
            child.restarts += 1
            child.restart_at = time.monotonic() + delay
            self._say(f'{spec.name} {reason}; restart {child.restarts}/{spec.max_restarts} in {delay:.1f} s')
        else:
            self._say(f'{spec.name} {reason}; gave up after {spec.max_restarts} restarts, stopping the graph')
            child.finished = True
            self._exit_status = 1
            self._stop.set()

    def _supervise(self) -> None:
        while not self._stop.is_set():
            now = time.monotonic()
            for child in self._children:
                if child.finished:
                    continue
                if child.process is not None and child.restart_at is None:
                    returncode = child.process.poll()
                    if returncode is not None:
                        self._on_exit(child, returncode)
                elif child.restart_at is not None and now >= child.restart_at:
                    self._start(child)
            self._stop.wait(0.05)

    def _stop_all(self) -> None:
        ordered = sorted(self._children, key=lambda c: c.spec.shutdown_order)
        for order, group in groupby(ordered, key=lambda c: c.spec.shutdown_order):
            running = [c for c in group if c.process is not None and c.process.poll() is None]
            if not running:
                continue
            self._say(f"stopping {', '.join(c.spec.name for c in running)} (shutdown_order {order})")
            for child in running:
                os.killpg(child.process.pid, signal.SIGINT)
            deadline = time.monotonic() + self.graph.shutdown_timeout
            for child in running:
                try:
                    child.process.wait(timeout=max(0.0, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    self._say(f'{child.spec.name} did not stop within {self.graph.shutdown_timeout:.1f} s; killing it')
                    os.killpg(child.process.pid, signal.SIGKILL)
                    child.process.wait()
        for child in self._children:
            if child.log_thread is not None:
                child.log_thread.join(timeout=2.0)

    # --- public -------------------------------------------------------------------------
    def pids(self) -> dict[str, int]:
        """The process id of each node running now (thread-safe enough for a sampler: a snapshot)."""
        return {child.spec.name: child.process.pid for child in list(self._children)
                if child.process is not None and child.process.returncode is None}

    def request_stop(self, *_: object) -> None:
        """Ask the runner to stop the graph (safe from a signal handler)."""
        self._stop.set()

    def run(self) -> int:
        """Start every node, supervise until stopped; return the graph's exit status."""
        previous = {sig: signal.signal(sig, self.request_stop) for sig in (signal.SIGINT, signal.SIGTERM)}
        try:
            for child in self._children:
                self._start(child)
            self._supervise()
        finally:
            self._stop_all()
            for sig, handler in previous.items():
                signal.signal(sig, handler)
            self._say(f'all nodes stopped (status {self._exit_status})')
        return self._exit_status

"""Test helpers shared by every package's tests: isolated ROS domains and node processes.

Tests start real nodes as real processes over Fast DDS on loopback. Each test gets
its own ROS_DOMAIN_ID so concurrent tests (or a graph a developer left running)
never see each other's topics.
"""
from __future__ import annotations

from collections.abc import Callable, Iterator, Sequence
import contextlib
import fcntl
import os
from pathlib import Path
import random
import signal
import subprocess
import tempfile
import threading
import time

_DOMAIN_FIRST, _DOMAIN_COUNT = 120, 100


@contextlib.contextmanager
def reserved_domain_id() -> Iterator[int]:
    """A ROS domain id that no other test, in this or any concurrent test run, holds.

    Reservations are advisory file locks, so they vanish with the process holding them.
    """
    lock_dir = Path(tempfile.gettempdir()) / 'weedbot-ros-domains'
    lock_dir.mkdir(exist_ok=True)
    candidates = list(range(_DOMAIN_FIRST, _DOMAIN_FIRST + _DOMAIN_COUNT))
    random.shuffle(candidates)
    for domain_id in candidates:
        lock = (lock_dir / f'{domain_id}.lock').open('w')
        try:
            fcntl.flock(lock, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            lock.close()
            continue
        try:
            yield domain_id
        finally:
            lock.close()
        return
    raise RuntimeError(f'all {_DOMAIN_COUNT} test ROS domain ids are in use')


def ros_env(domain_id: int, **extra: str) -> dict[str, str]:
    return {
        **os.environ,
        'ROS_DOMAIN_ID': str(domain_id),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
        'PYTHONUNBUFFERED': '1',
        'RCUTILS_COLORIZED_OUTPUT': '0',
        **extra,
    }


class Process:
    """A child process whose combined output is collected line by line as it runs.

    Every one started is remembered until `kill_leftovers` (the root conftest calls it
    after each test), so a failing test never leaves a node running behind it.
    """

    started: list[Process] = []

    def __init__(self, command: Sequence[str | Path], env: dict[str, str], cwd: Path | None = None) -> None:
        self.command = [str(c) for c in command]
        self.lines: list[str] = []
        self._changed = threading.Condition()
        self.popen = subprocess.Popen(
            self.command, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, env=env, cwd=cwd,
            start_new_session=True)
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()
        Process.started.append(self)

    def _read(self) -> None:
        for raw in iter(self.popen.stdout.readline, b''):
            with self._changed:
                self.lines.append(raw.decode(errors='replace').rstrip('\n'))
                self._changed.notify_all()
        with self._changed:
            self._changed.notify_all()

    @property
    def output(self) -> str:
        return '\n'.join(self.lines)

    def wait_for_line(self, matches: Callable[[str], bool] | str, timeout: float = 20.0, start: int = 0) -> str:
        """Block until an output line (from index `start`) matches; fail with the output so far."""
        test = (lambda line: matches in line) if isinstance(matches, str) else matches
        deadline = time.monotonic() + timeout
        with self._changed:
            while True:
                for line in self.lines[start:]:
                    if test(line):
                        return line
                remaining = deadline - time.monotonic()
                if remaining <= 0 or (self.popen.poll() is not None and not self._reader.is_alive()):
                    raise AssertionError(f'no line matching {matches!r} from {self.command[0]}; output:\n{self.output}')
                self._changed.wait(min(remaining, 0.2))

    def signal(self, signum: int = signal.SIGINT) -> None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signum)

    def wait(self, timeout: float = 20.0) -> int:
        try:
            code = self.popen.wait(timeout=timeout)
        except subprocess.TimeoutExpired:
            self.kill()
            raise AssertionError(f'{self.command[0]} did not exit within {timeout} s; output:\n{self.output}') from None
        self._reader.join(timeout=5.0)
        return code

    def stop(self, timeout: float = 20.0) -> int:
        """SIGINT (Ctrl-C), then wait for a clean exit."""
        self.signal(signal.SIGINT)
        return self.wait(timeout)

    def kill(self) -> None:
        if self.popen.poll() is None:
            os.killpg(self.popen.pid, signal.SIGKILL)
            self.popen.wait()


def kill_leftovers() -> list[str]:
    """Kill every Process still running; returns their commands (what a test left behind)."""
    leftovers = [process.command[0] for process in Process.started if process.popen.poll() is None]
    for process in Process.started:
        process.kill()
    Process.started.clear()
    return leftovers


def pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    # A zombie is dead for our purposes.
    try:
        return Path(f'/proc/{pid}/stat').read_text().split()[2] != 'Z'
    except OSError:
        return False


class DiagnosticsPeer:
    """A test's own rclpy node (in its own context): publishers towards a node under test, and its counters.

    The counters are that node's /diagnostics values, for tests that feed bad input and check it was counted.

        with DiagnosticsPeer() as peer:
            publisher = peer.publisher(Image, '/stereo/left/image_rect')
            values = peer.publish_until(lambda: publisher.publish(bad), '/disparity', 'bad images')
    """

    def __init__(self, name: str = 'test_peer') -> None:
        from diagnostic_msgs.msg import DiagnosticArray
        import rclpy
        from rclpy.executors import SingleThreadedExecutor

        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = rclpy.create_node(name, context=self.context)
        self.statuses: list = []
        self.node.create_subscription(DiagnosticArray, '/diagnostics', lambda m: self.statuses.extend(m.status), 10)
        self.executor = SingleThreadedExecutor(context=self.context)
        self.executor.add_node(self.node)

    def __enter__(self) -> DiagnosticsPeer:
        return self

    def __exit__(self, *_exc) -> None:
        import rclpy

        self.node.destroy_node()
        rclpy.shutdown(context=self.context)

    def publisher(self, kind, topic: str):
        from weed_common.qos import publisher_qos

        return self.node.create_publisher(kind, topic, publisher_qos())

    def values(self, node_name: str) -> dict[str, str]:
        """The newest value of each key the named node reported."""
        return {v.key: v.value for s in self.statuses if s.name == node_name for v in s.values}

    def spin_until(self, done: Callable[[], bool], timeout: float = 10.0, each: Callable[[], None] | None = None,
                   explain: Callable[[], str] | None = None) -> None:
        """Spin (calling `each` every turn) until `done()`; AssertionError with `explain()` on timeout."""
        deadline = time.monotonic() + timeout
        while not done():
            assert time.monotonic() < deadline, f'timed out{": " + explain() if explain else ""}'
            if each is not None:
                each()
            self.executor.spin_once(timeout_sec=0.05)

    def publish_until(self, publish: Callable[[], None], node_name: str, counter: str,
                      tries: int = 300, period_s: float = 0.05) -> dict[str, str]:
        """Call `publish` until `node_name`'s /diagnostics has counted `counter`; its last values."""
        for _ in range(tries):
            publish()
            self.executor.spin_once(timeout_sec=period_s)
            values = self.values(node_name)
            if int(values.get(f'{counter} total', 0)):
                return values
        raise AssertionError(f'{node_name} never counted {counter!r}: {self.values(node_name)}')


class FakeClock:
    """A clock in ns that moves only when told."""

    def __init__(self, start_s: float = 100.0) -> None:
        self.ns = int(start_s * 1e9)

    def __call__(self) -> int:
        return self.ns

    def advance(self, seconds: float) -> None:
        self.ns += int(round(seconds * 1e9))

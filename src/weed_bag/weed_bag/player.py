"""The bag player node: publishes a bag's stored bytes with their recorded timing."""
from __future__ import annotations

from dataclasses import dataclass, field
import sys
import threading
import time

from rclpy.duration import Duration
from rclpy.node import Node
from rosgraph_msgs.msg import Clock
from std_srvs.srv import Trigger

from weed_bag.errors import BagError
from weed_bag.qos import publisher_for
from weed_bag.reader import BagReader
from weed_bag.types import message_class
from weed_common.cdr import CdrError, has_header, header_stamp_ns, with_header_stamp_ns
from weed_common.qos import publisher_qos

SUBSCRIBERS_SETTLE_S = 0.5


@dataclass
class PlayOptions:
    bag: str
    rate: float = 1.0
    loop: bool = False
    passes: int = 0              # with loop: stop after this many passes (0: when stopped)
    # With loop: each pass after the first plays one pass later in time (header stamps, /clock), so that
    # nodes which pair or order frames by stamp take a looped bag for one long recording.
    restamp: bool = False
    # Stamp each frame with the wall-clock time it is played, as a camera stamps its captures (the
    # messages sharing a stamp in the bag share the new one): the graph then runs on the wall clock,
    # as on the robot, with no /clock.
    restamp_now: bool = False
    # Read the played messages into memory before the first is played, so that reading and decompressing
    # the bag (every pass of a loop) takes no CPU while the graph works: a bag that fits in memory.
    preload: bool = False
    start_offset_s: float = 0.0
    duration_s: float = 0.0
    topics: list[str] = field(default_factory=list)
    remap: dict[str, str] = field(default_factory=dict)
    start_paused: bool = False
    clock_hz: float = 0.0
    wait_for_subscribers_s: float = 0.0
    expect_subscribers: dict[str, int] = field(default_factory=dict)   # topic: subscribers to wait for
    delay_s: float = 0.0
    hold_s: float = 0.0          # stay this long after the last message (the graph finishes its work)
    # (awaited topic, played topic): end the hold early once the awaited topic has published a
    # message stamped with the last played message's stamp (the graph's output of the last frame).
    hold_until: tuple[str, str] | None = None
    hold_grace_s: float = 0.0    # with hold_until: stay this long more once that output is out
    # Play what can be read (a truncated file's messages before the damage, the topics of known types)
    # instead of refusing the bag; `BagPlayer.skipped` says what was left out.
    skip_unreadable: bool = False
    progress: bool = True


class BagPlayer(Node):
    """Publishes a bag; `play()` blocks until it is done (or shutdown), spinning is separate.

    Services `~/pause`, `~/resume` and `~/toggle_paused` (std_srvs/Trigger) control it;
    `request_stop()` (what Ctrl-C calls) ends `play()` within 0.1 s.
    """

    def __init__(self, options: PlayOptions) -> None:
        super().__init__('bag_player')
        if options.rate <= 0:
            raise ValueError(f'--rate must be positive, got {options.rate}')
        if options.passes < 0:
            raise ValueError(f'--passes must be 0 or more, got {options.passes}')
        if options.restamp_now and (options.clock_hz > 0 or options.restamp):
            raise ValueError('--restamp-now stamps frames with the wall clock: it takes neither --clock nor --restamp')
        self._options = options
        self._reader = BagReader(options.bag, salvage=options.skip_unreadable)
        self.skipped = list(self._reader.skipped)   # one line per part of the bag not played
        self._topics = options.topics or sorted(self._reader.topics)
        self._reader.check_topics(self._topics)
        self._topic_publishers = {}
        for topic in self._topics:
            info = self._reader.topics[topic]
            try:
                kind = message_class(info.type)
            except BagError as exc:
                if not options.skip_unreadable:
                    raise
                self.skipped.append(f'{topic}: {exc}; its {info.message_count} message(s) are not played')
                continue
            self._topic_publishers[topic] = self.create_publisher(
                kind, options.remap.get(topic, topic), publisher_for(info.offered_qos_profiles))
        self._topics = [topic for topic in self._topics if topic in self._topic_publishers]
        self._stop = threading.Event()
        self._resumed = threading.Event()
        if not options.start_paused:
            self._resumed.set()
        self._bag_time_ns = 0
        self._last_played_stamp_ns: int | None = None
        self._newest_awaited_stamp_ns = -1
        if options.hold_until:
            self._reader.check_topics([options.hold_until[1]])
        # Wall time (monotonic) at which the bag's time `_clock_start_ns` would have been played:
        # /clock runs on from it at `rate`, between messages and through --hold, until a pause.
        self._clock_start_ns = 0
        self._wall_origin: float | None = None
        # A loop that replays the same stamps keeps /clock inside the played window, also while the next
        # pass starts (a busy machine can take a while to read it): None = no limit.
        self._clock_limit_ns: int | None = None
        self.create_service(Trigger, '~/pause', self._on_pause)
        self.create_service(Trigger, '~/resume', self._on_resume)
        self.create_service(Trigger, '~/toggle_paused', self._on_toggle)
        if options.clock_hz > 0:
            self._clock_publisher = self.create_publisher(Clock, '/clock', 10)
            self.create_timer(1.0 / options.clock_hz, self._publish_clock)

    # --- control ------------------------------------------------------------------
    def _on_pause(self, _request, response):
        self._resumed.clear()
        response.success, response.message = True, 'paused'
        return response

    def _on_resume(self, _request, response):
        self._resumed.set()
        response.success, response.message = True, 'playing'
        return response

    def _on_toggle(self, request, response):
        return (self._on_pause if self._resumed.is_set() else self._on_resume)(request, response)

    def _publish_clock(self) -> None:
        """Bag time as the replay goes: continuous while playing, frozen while paused."""
        if not self._bag_time_ns:
            return
        now_ns = self._bag_time_ns
        if self._wall_origin is not None and self._resumed.is_set():
            elapsed_ns = int((time.monotonic() - self._wall_origin) * self._options.rate * 1e9)
            now_ns = max(now_ns, self._clock_start_ns + elapsed_ns)
            if self._clock_limit_ns is not None:
                now_ns = min(now_ns, self._clock_limit_ns)
        msg = Clock()
        msg.clock.sec, msg.clock.nanosec = divmod(now_ns, 1_000_000_000)
        self._clock_publisher.publish(msg)

    def _subscribe_awaited(self, topic: str, timeout_s: float = 10.0) -> bool:
        """Listen to the awaited output; its type comes from the graph (it is not in the bag).

        Called once the subscribers are there, so its publisher is normally up already.
        """
        deadline = time.monotonic() + timeout_s
        while self._running():
            types = dict(self.get_topic_names_and_types()).get(topic)
            if types:
                self.create_subscription(message_class(types[0]), topic, self._on_awaited, publisher_qos(), raw=True)
                return True
            if time.monotonic() > deadline:
                self.get_logger().warn(f'--hold-until: nothing publishes {topic}; holding the full --hold')
                return False
            time.sleep(0.1)
        return False

    def _on_awaited(self, data: bytes) -> None:
        try:
            self._newest_awaited_stamp_ns = max(self._newest_awaited_stamp_ns, header_stamp_ns(data))
        except CdrError:
            pass   # a message without a header stamp cannot say which frame it is

    def _output_complete(self) -> bool:
        return self._last_played_stamp_ns is not None and self._newest_awaited_stamp_ns >= self._last_played_stamp_ns

    # --- playing ------------------------------------------------------------------
    def request_stop(self) -> None:
        """Stop playing soon (safe from a signal handler)."""
        self._stop.set()

    def _running(self) -> bool:
        return self.context.ok() and not self._stop.is_set()

    def _wait_for_subscribers(self) -> None:
        """Wait until every topic has a subscriber (or its `expect_subscribers` count) and the counts have settled.

        A graph often has several consumers per topic (a monitor and a recorder); the
        first to connect must not start the replay while the others are still matching.
        A consumer that takes seconds to start (a detector loading its model) is waited for
        by naming how many subscribers its topic will have. Topics are named as published
        (after --remap), here and in the warnings.
        """
        deadline = time.monotonic() + self._options.wait_for_subscribers_s
        publishers = list(self._topic_publishers.values())
        expected = self._options.expect_subscribers
        wanted = [expected.get(p.topic_name, 1) for p in publishers]
        counts, stable_since = None, time.monotonic()
        while self._running() and time.monotonic() < deadline:
            now_counts = [p.get_subscription_count() for p in publishers]
            if now_counts != counts:
                counts, stable_since = now_counts, time.monotonic()
            if (all(c >= w for c, w in zip(counts, wanted))
                    and time.monotonic() - stable_since >= SUBSCRIBERS_SETTLE_S):
                return
            time.sleep(0.02)
        short = [f'{p.topic_name} ({p.get_subscription_count()} of {expected[p.topic_name]})' for p in publishers
                 if p.get_subscription_count() < expected.get(p.topic_name, 0)]
        if short:
            self.get_logger().warn(f'playing with fewer subscribers than expected on {", ".join(short)}')
        lonely = [p.topic_name for p in publishers if p.get_subscription_count() == 0]
        if lonely:
            self.get_logger().warn(f'playing although nobody subscribes to {", ".join(lonely)}')

    def play(self) -> int:
        """Publish the bag (repeatedly with loop); return the number of messages published."""
        opts = self._options
        if opts.wait_for_subscribers_s > 0:
            self._wait_for_subscribers()
        awaiting = opts.hold_until is not None and self._subscribe_awaited(opts.hold_until[0])
        if opts.delay_s > 0:
            time.sleep(opts.delay_s)
        start_ns = self._reader.metadata.starting_time_ns + int(opts.start_offset_s * 1e9)
        end_ns = start_ns + int(opts.duration_s * 1e9) if opts.duration_s > 0 else None
        total = sum(self._reader.topics[t].message_count for t in self._topics)
        published = 0
        progress = _Progress(self, total, enabled=opts.progress)
        restamp = opts.loop and opts.restamp
        # Passes that follow one another on one timeline, the next a frame after the last (new frames each).
        continuous = restamp or opts.restamp_now
        passes_played = 0
        if opts.loop and not continuous:
            metadata = self._reader.metadata
            self._clock_limit_ns = end_ns if end_ns is not None else metadata.starting_time_ns + metadata.duration_ns
        stamped = {t: has_header(message_class(self._reader.topics[t].type)) for t in self._topics}  # restamp these
        preloaded = list(self._reader.messages(self._topics, start_ns, end_ns)) if opts.preload else None
        shift_ns = 0                  # how much later than recorded this pass plays (a continuous loop)
        first_pass_log_times: set[int] = set()
        wall_origin = None
        while self._running():
            if not continuous:
                wall_origin = None    # each pass starts at once after the one before
            now_stamps = _WallStamps()   # each pass's frames are new ones
            messages = preloaded if preloaded is not None else self._reader.messages(self._topics, start_ns, end_ns)
            for message in messages:
                if not self._running():
                    break
                if not self._resumed.is_set():
                    paused_at = time.monotonic()
                    while self._running() and not self._resumed.wait(0.1):
                        pass
                    if wall_origin is not None:
                        wall_origin += time.monotonic() - paused_at
                        self._wall_origin = wall_origin
                log_time_ns = message.log_time_ns + shift_ns
                offset_s = (log_time_ns - start_ns) / 1e9 / opts.rate
                if wall_origin is None:
                    wall_origin = time.monotonic() - offset_s
                    self._clock_start_ns, self._wall_origin = start_ns, wall_origin
                delay = wall_origin + offset_s - time.monotonic()
                while delay > 0 and self._running():
                    time.sleep(min(delay, 0.1))
                    delay = wall_origin + offset_s - time.monotonic()
                self._bag_time_ns = log_time_ns
                data = message.data
                if opts.restamp_now:
                    if stamped[message.topic]:
                        data = with_header_stamp_ns(data, now_stamps.of(header_stamp_ns(data)))
                elif shift_ns:
                    if stamped[message.topic]:
                        data = with_header_stamp_ns(data, header_stamp_ns(data) + shift_ns)
                if continuous and not shift_ns:
                    first_pass_log_times.add(message.log_time_ns)
                try:
                    self._topic_publishers[message.topic].publish(data)
                except Exception:
                    if self._running():
                        raise
                    break  # Ctrl-C invalidated the context between the check and the publish
                published += 1
                progress.update(message.topic)
                if opts.hold_until and message.topic == opts.hold_until[1]:
                    self._last_played_stamp_ns = header_stamp_ns(data)
            passes_played += 1
            if not opts.loop or passes_played == opts.passes:
                break
            if continuous and self._running():
                shift_ns += pass_length_ns(sorted(first_pass_log_times))
        progress.close()
        if self._running():  # let reliable subscribers take the last messages before exiting
            for publisher in self._topic_publishers.values():
                publisher.wait_for_all_acked(Duration(seconds=5))
        held_until = time.monotonic() + opts.hold_s
        while self._running() and time.monotonic() < held_until:
            if awaiting and self._output_complete():
                awaiting = False
                held_until = min(held_until, time.monotonic() + opts.hold_grace_s)
            time.sleep(0.05)
        return published


class _WallStamps:
    """A bag stamp's wall-clock stamp: the time the first message with it is played (`--restamp-now`)."""

    KEPT = 64   # a frame's messages are played together: the newest stamps are enough

    def __init__(self) -> None:
        self._by_bag_stamp: dict[int, int] = {}

    def of(self, bag_stamp_ns: int) -> int:
        stamp = self._by_bag_stamp.get(bag_stamp_ns)
        if stamp is None:
            if len(self._by_bag_stamp) >= self.KEPT:
                del self._by_bag_stamp[next(iter(self._by_bag_stamp))]
            stamp = self._by_bag_stamp[bag_stamp_ns] = time.time_ns()
        return stamp


def pass_length_ns(log_times_ns: list[int]) -> int:
    """How long one pass of a looped bag lasts.

    From its first message to its last, and one typical interval more (the median between its distinct log
    times), so the next pass starts a frame later.
    """
    if len(log_times_ns) < 2:
        raise ValueError('--restamp needs messages at two or more times in the played part of the bag')
    intervals = sorted(b - a for a, b in zip(log_times_ns, log_times_ns[1:]))
    return log_times_ns[-1] - log_times_ns[0] + intervals[len(intervals) // 2]


class _Progress:
    """A bar on a terminal, a log line every few seconds otherwise."""

    def __init__(self, node: Node, total: int, *, enabled: bool) -> None:
        self._node, self._total, self._count, self._last = node, total, 0, time.monotonic()
        self._bar = None
        if enabled and sys.stderr.isatty():
            from tqdm import tqdm
            self._bar = tqdm(total=total, unit='msg', desc='playing', file=sys.stderr)
        self._enabled = enabled

    def update(self, topic: str) -> None:
        self._count += 1
        if self._bar is not None:
            self._bar.update(1)
        elif self._enabled and time.monotonic() - self._last >= 5.0:
            self._node.get_logger().info(f'played {self._count}/{self._total} messages (last on {topic})')
            self._last = time.monotonic()

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()

"""`foxglove-probe`: what a Foxglove WebSocket server serves, without the Foxglove app.

    ./ws run weed_bringup foxglove-probe [--url ws://127.0.0.1:8765] [--duration 10]

Connects as the app does (subprotocol foxglove.sdk.v1, or the older foxglove.websocket.v1), subscribes
to every advertised channel and prints, per channel, its schema, the messages received, their rate
and size: a check of `./ws main --view` from the robot's own shell, or over an ssh tunnel.
"""
from __future__ import annotations

import argparse
from collections.abc import Iterator
import contextlib
import json
import struct
import sys
import time

from websockets.exceptions import ConnectionClosed
from websockets.sync.client import connect

# The Foxglove app offers both names; foxglove-sdk's server speaks the newer one.
SUBPROTOCOLS = ['foxglove.sdk.v1', 'foxglove.websocket.v1']
MESSAGE_DATA = 0x01   # binary frame opcode: uint32 subscription id, uint64 log time (ns), then the message
MESSAGE_HEADER = struct.Struct('<BIQ')


class FoxgloveClient:
    """The client side of the Foxglove WebSocket protocol: advertised channels, subscriptions, message frames."""

    def __init__(self, socket) -> None:
        self.socket = socket
        self.channels: dict[str, dict] = {}        # topic -> the server's channel description
        self.frames: dict[int, list[bytes]] = {}   # subscription id -> message payloads (the CDR), in order
        self.arrivals: dict[int, list[float]] = {}   # subscription id -> monotonic arrival times
        self.closed = False                          # the server closed the connection

    @classmethod
    @contextlib.contextmanager
    def connect(cls, url: str, timeout_s: float = 10.0) -> Iterator[FoxgloveClient]:
        """A client connected to `url` for the `with` block; OSError when no server answers."""
        with connect(url, subprotocols=SUBPROTOCOLS, proxy=None, open_timeout=timeout_s) as socket:
            yield cls(socket)

    def read(self, wait_s: float = 0.01) -> None:
        """Every frame that arrives within `wait_s` of the last one."""
        while True:
            try:
                message = self.socket.recv(timeout=wait_s)
            except TimeoutError:
                return
            except ConnectionClosed:
                self.closed = True
                return
            if isinstance(message, str):
                document = json.loads(message)
                if document['op'] == 'advertise':
                    self.channels.update({c['topic']: c for c in document['channels']})
            elif message[0] == MESSAGE_DATA:
                _, subscription, _log_time = MESSAGE_HEADER.unpack_from(message)
                self.frames.setdefault(subscription, []).append(message[MESSAGE_HEADER.size:])
                self.arrivals.setdefault(subscription, []).append(time.monotonic())

    def subscribe(self, topics: dict[int, str]) -> None:
        """Subscribe to channels by topic: {subscription id: topic}."""
        self.send(op='subscribe', subscriptions=[{'id': i, 'channelId': self.channels[t]['id']}
                                                 for i, t in topics.items()])

    def send(self, **document) -> None:
        self.socket.send(json.dumps(document))


def report(client: FoxgloveClient, subscriptions: dict[int, str]) -> list[str]:
    """One line per subscribed channel: schema, messages, rate, size."""
    lines = []
    for subscription, topic in sorted(subscriptions.items(), key=lambda item: item[1]):
        frames, arrivals = client.frames.get(subscription, []), client.arrivals.get(subscription, [])
        span = arrivals[-1] - arrivals[0] if len(arrivals) > 1 else 0.0
        rate = f'{(len(arrivals) - 1) / span:.2f}/s' if span > 0 else '-'
        size = f'{sum(map(len, frames)) // len(frames):,} B' if frames else '-'
        lines.append(f"{topic} [{client.channels[topic]['schemaName']}]: {len(frames)} messages, {rate}, {size}")
    return lines


def listen(client: FoxgloveClient, duration_s: float) -> tuple[dict[int, str], float]:
    """Subscribe to every channel as it is advertised, for `duration_s` or until the server closes."""
    subscriptions: dict[int, str] = {}
    start = time.monotonic()
    while time.monotonic() < start + duration_s and not client.closed:
        client.read(wait_s=0.1)
        new = [t for t in client.channels if t not in subscriptions.values()]
        if new:
            first = max(subscriptions, default=0) + 1
            fresh = {first + k: topic for k, topic in enumerate(new)}
            client.subscribe(fresh)
            subscriptions.update(fresh)
    return subscriptions, time.monotonic() - start


def main(argv: list[str] | None = None) -> int:
    p = argparse.ArgumentParser(prog='foxglove-probe', description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument('--url', default='ws://127.0.0.1:8765', help='the server (default: the bridge on this machine)')
    p.add_argument('--duration', type=float, default=10.0, help='seconds to listen after connecting')
    p.add_argument('--connect-timeout', type=float, default=10.0, help='seconds to keep trying to connect')
    args = p.parse_args(argv)
    deadline = time.monotonic() + args.connect_timeout
    while True:
        try:
            with FoxgloveClient.connect(args.url, timeout_s=max(deadline - time.monotonic(), 0.5)) as client:
                subscriptions, listened = listen(client, args.duration)
            break
        except OSError as exc:
            if time.monotonic() > deadline:
                print(f'foxglove-probe: no server at {args.url} ({exc})', file=sys.stderr)
                return 1
            time.sleep(0.5)
    ending = ', then the server closed the connection' if client.closed else ''
    print(f'{args.url} ({client.socket.subprotocol}): {len(client.channels)} channels, listened '
          f'{listened:.1f} s{ending}')
    for line in report(client, subscriptions):
        print(f'  {line}')
    return 0


def entry_point() -> None:
    sys.exit(main())

"""Stamp pairing: exact and tolerant sets, drops counted, nothing queued without bound."""
from __future__ import annotations

import pytest

from weed_common.sync import StampSynchronizer

MS = 1_000_000


def test_exact_pairs_in_any_arrival_order():
    sync = StampSynchronizer(2)
    assert sync.add(0, 100 * MS, 'L1') is None
    assert sync.add(1, 100 * MS, 'R1') == (100 * MS, ['L1', 'R1'])
    assert sync.add(1, 200 * MS, 'R2') is None
    assert sync.add(0, 200 * MS, 'L2') == (200 * MS, ['L2', 'R2'])
    assert sync.counters.unpaired == sync.counters.overflow == sync.counters.out_of_order == 0


def test_a_lost_partner_drops_the_orphan_when_a_newer_set_completes():
    sync = StampSynchronizer(2)
    sync.add(0, 100 * MS, 'L1')           # R1 never arrives
    sync.add(0, 200 * MS, 'L2')
    assert sync.add(1, 200 * MS, 'R2') == (200 * MS, ['L2', 'R2'])
    assert sync.counters.unpaired == 1
    assert sync.add(1, 100 * MS, 'R1 late') is None  # older than the last set
    assert sync.counters.out_of_order == 1


def test_tolerance_pairs_unsynchronised_cameras_with_the_nearest_stamp():
    sync = StampSynchronizer(2, tolerance_ns=5 * MS)
    sync.add(1, 97 * MS, 'R early')
    sync.add(1, 103 * MS, 'R near')
    assert sync.add(0, 102 * MS, 'L') == (102 * MS, ['L', 'R near'])
    assert sync.counters.unpaired == 1  # 'R early' lost to the nearer one
    assert StampSynchronizer(2).add(0, 1, 'x') is None


def test_three_inputs_and_a_bounded_queue():
    sync = StampSynchronizer(3, queue_size=2)
    for stamp in (1, 2, 3):
        sync.add(0, stamp * MS, f'a{stamp}')
    assert sync.counters.overflow == 1  # a1 pushed out
    sync.add(1, 3 * MS, 'b3')
    assert sync.add(2, 3 * MS, 'c3') == (3 * MS, ['a3', 'b3', 'c3'])
    assert sync.counters.unpaired == 1  # a2


def test_duplicate_stamps_are_used_once():
    sync = StampSynchronizer(2)
    sync.add(0, 5 * MS, 'L')
    assert sync.add(1, 5 * MS, 'R') is not None
    assert sync.add(0, 5 * MS, 'L again') is None and sync.counters.out_of_order == 1


def test_bad_arguments_are_refused():
    with pytest.raises(ValueError):
        StampSynchronizer(1)
    with pytest.raises(ValueError):
        StampSynchronizer(2, tolerance_ns=-1)


def test_take_drops_reports_each_dropped_message_once():
    sync = StampSynchronizer(2, queue_size=1)
    sync.add(0, 10, 'a')
    sync.add(0, 20, 'b')        # pushes 'a' out of the full queue
    assert sync.take_drops() == 1 and sync.take_drops() == 0
    sync.add(1, 20, 'B')        # completes (20); nothing dropped
    sync.add(1, 5, 'late')      # older than the last set
    assert sync.take_drops() == 1 and sync.counters.dropped == 2

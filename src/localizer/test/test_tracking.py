"""Tracking: stable ids, velocity estimates, class gating, expiry."""
from __future__ import annotations

from collections import deque

import numpy as np
import pytest

from localizer.tracking import BedMotion, Measurement, Track, Tracker, TrackerOptions

PERIOD_NS = 100_000_000   # 10 Hz


def test_targets_on_a_belt_keep_their_ids_and_get_the_belt_velocity():
    tracker = Tracker()
    velocity = np.array([0.05, 0.0, 0.0])   # 50 mm/s, 5 mm a frame
    starts = [np.array([0.0, 0.0, 0.3]), np.array([0.012, 0.01, 0.3])]   # 15.6 mm apart
    noise = np.random.default_rng(0)
    ids = []
    for frame in range(12):
        measurements = [Measurement(3, p + velocity * frame * 0.1 + noise.normal(0, 0.0005, 3)) for p in starts]
        tracks = tracker.update(frame * PERIOD_NS, measurements)
        ids.append([t.track_id for t in tracks])
    assert all(row == [1, 2] for row in ids)
    for track in tracks:
        np.testing.assert_allclose(track.velocity, velocity, atol=0.01)
        # Predicted to a firing time 200 ms later: within 3 mm of where the plant will be.
        true_later = starts[track.track_id - 1] + velocity * (11 * 0.1 + 0.2)
        assert np.linalg.norm(track.predict(11 * PERIOD_NS + 200_000_000) - true_later) < 0.003


def test_another_class_when_matching_classes_or_a_far_jump_starts_a_new_track():
    tracker = Tracker(TrackerOptions(gate_m=0.02, match_class=True))
    first = tracker.update(0, [Measurement(1, np.zeros(3))])[0]
    other_class = tracker.update(PERIOD_NS, [Measurement(2, np.zeros(3))])[0]
    assert other_class.track_id != first.track_id
    # Seen once, a track gates within gate_m plus what max_speed_m_s covers: 20 + 30 mm after 200 ms.
    far = tracker.update(2 * PERIOD_NS, [Measurement(1, np.array([0.06, 0, 0]))])[0]
    assert far.track_id not in (first.track_id, other_class.track_id)


def test_a_class_that_flips_keeps_its_track_by_default():
    tracker = Tracker()
    first = tracker.update(0, [Measurement(1, np.zeros(3))])[0].track_id
    assert tracker.update(PERIOD_NS, [Measurement(4, np.array([0.001, 0, 0]))])[0].track_id == first


def test_a_moving_bed_seen_once_a_second_keeps_its_ids():
    # The pipeline gets one frame a second through on a slow CPU: the bed moves 50 mm between frames,
    # more than gate_m, before the track has a velocity to predict with.
    tracker = Tracker()
    velocity = np.array([0.05, 0.0, 0.0])
    starts = [np.array([0.0, 0.0, 0.3]), np.array([0.0, 0.06, 0.3])]
    for second in range(6):
        tracks = tracker.update(second * 1_000_000_000, [Measurement(0, p + velocity * second) for p in starts])
        assert [t.track_id for t in tracks] == [1, 2]
    np.testing.assert_allclose(tracks[0].velocity, velocity, atol=1e-9)


def test_a_steady_plant_gets_its_velocity_from_the_second_sighting_on_without_overshoot():
    # The frames the laser shoots from are a track's second to fourth: its velocity must be right then.
    tracker = Tracker()
    velocity = np.array([0.05, 0.01, 0.0])
    for frame in range(5):
        position = np.array([0.0, 0.0, 0.3]) + velocity * frame * 0.7
        (track,) = tracker.update(frame * 700_000_000, [Measurement(0, position)])
        if frame:
            np.testing.assert_allclose(track.velocity, velocity, atol=1e-9)


def test_unseen_tracks_expire_and_ids_are_not_reused():
    tracker = Tracker(TrackerOptions(max_unseen_s=0.25))
    first = tracker.update(0, [Measurement(1, np.zeros(3))])[0].track_id
    assert tracker.update(2 * PERIOD_NS, [Measurement(1, np.zeros(3))])[0].track_id == first
    later = tracker.update(6 * PERIOD_NS, [Measurement(1, np.zeros(3))])[0].track_id   # 400 ms unseen
    assert later != first and len(tracker.tracks) == 1


def test_invalid_options_are_refused():
    with pytest.raises(ValueError, match='tracker options'):
        TrackerOptions(alpha=0.0)


def test_the_bed_velocity_is_the_median_of_the_newest_fitted_velocities():
    bed = BedMotion(samples=4)
    belt = np.array([0.1, 0.0, 0.0])

    def track(velocity, measured: int = 3) -> Track:
        history = [(k * PERIOD_NS, np.asarray(velocity) * k * 0.1) for k in range(measured)]
        return Track(0, 0, np.zeros(3), np.asarray(velocity, float), hits=measured, history=deque(history, maxlen=10))

    assert bed.update([Track(0, 0, np.zeros(3))]) is None                        # no track seen twice yet
    assert bed.update([track(belt * 0.5, measured=2)]) == pytest.approx(belt * 0.5)   # only a young one so far
    assert bed.update([track(belt * 0.9), track(belt * 1.1)]) == pytest.approx(belt)  # the young one no longer counts
    # One track that continued on the wrong plant, alone in its frame: the earlier ones outvote it.
    assert bed.update([track(-belt)]) == pytest.approx(belt * 0.9)
    # The oldest samples go as new ones come: 1.1, -1, 1, 1 of the belt's speed.
    assert bed.update([track(belt), track(belt)]) == pytest.approx(belt)
    # A frame with no plant seen before changes nothing.
    assert bed.update([]) == pytest.approx(belt) and bed.velocity == pytest.approx(belt)
    # Crops give the bed's velocity only until a weed has: in their rows a track may continue on the neighbour.
    assert bed.update([], [track(-belt)]) == pytest.approx(belt)
    assert BedMotion(samples=4).update([], [track(belt)]) == pytest.approx(belt)


def test_options_refuse_a_bed_of_no_samples():
    with pytest.raises(ValueError):
        TrackerOptions(bed_samples=0)


def test_a_tracks_fitted_velocity_is_the_slope_through_its_measurements():
    tracker = Tracker()
    belt = np.array([0.1, 0.0, 0.0])
    wobble = [0.003, -0.003, 0.003, -0.003, 0.006]   # aim points 3 mm either side of the true path, the last 6
    for frame, error in enumerate(wobble):
        (track,) = tracker.update(frame * 5 * PERIOD_NS, [Measurement(0, belt * frame * 0.5 + [error, 0.0, 0.3])])
    # The slope of the line fitted through five points spanning 2 s: only the last point's 3 mm more count,
    # 3 mm x 1 s / 2.5 s² = 1.2 mm/s.
    np.testing.assert_allclose(track.fitted_velocity(), belt + [0.0012, 0.0, 0.0], atol=1e-9)
    short = Tracker()
    for frame in range(2):
        (young,) = short.update(frame * PERIOD_NS, [Measurement(0, belt * frame * 0.1)])
    np.testing.assert_allclose(young.fitted_velocity(), young.velocity)   # two measurements: the filter's


def test_with_the_beds_velocity_plants_in_a_row_keep_their_tracks_at_a_low_frame_rate():
    # Two plants 40 mm apart along a bed moving 50 mm between frames: predicted with no velocity of their
    # own (each seen once), the rear plant's new place is the nearest to the front one's old place.
    belt = np.array([0.1, 0.0, 0.0])
    starts = [np.array([0.0, 0.0, 0.3]), np.array([0.04, 0.0, 0.3])]
    for bed, expected in ((None, [2, 1]), (belt, [1, 2])):   # swapped, or kept
        tracker = Tracker()
        tracker.update(0, [Measurement(0, p) for p in starts])
        moved = tracker.update(5 * PERIOD_NS, [Measurement(0, p + belt * 0.5) for p in starts], bed)
        assert [t.track_id for t in moved] == expected

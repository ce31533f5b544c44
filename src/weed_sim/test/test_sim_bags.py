"""`sim bags --large`: the committed scenes by default, others from --seed, --frames for every sequence, --only."""
from __future__ import annotations

import numpy as np
import pytest

from weed_bag import BagReader
from weed_sim.cli import full_bags, main as sim_main

SEQUENCES = ['sim_static_300mm', 'sim_static_500mm', 'sim_static_800mm', 'sim_board_300mm', 'sim_conveyor_50mm_s']


def geometry(spec) -> np.ndarray:
    """The scene's triangles' vertices: ground relief, plants, the board's dots."""
    return spec.scene.vertices


def test_the_default_is_the_committed_set_seeds_and_frames_unchanged():
    specs = full_bags(scale=0.1)
    assert list(specs) == SEQUENCES
    # The seeds the committed bags were rendered from: the same seeds, the same bags, bit for bit.
    assert {name: spec.seed for name, spec in specs.items()} == {
        'sim_static_300mm': 700, 'sim_static_500mm': 900, 'sim_static_800mm': 1200, 'sim_board_300mm': 500,
        'sim_conveyor_50mm_s': 501}
    assert [spec.frames for spec in specs.values()] == [10, 10, 10, 10, 30]
    assert specs['sim_conveyor_50mm_s'].switches[0][0] == 15


def test_a_seed_draws_other_scenes_and_frames_apply_to_every_sequence():
    default, seeded, other = full_bags(0.1), full_bags(0.1, seed=7319), full_bags(0.1, frames=4, seed=7320)
    for name in SEQUENCES:
        assert not np.array_equal(geometry(default[name]), geometry(seeded[name])), name
        assert not np.array_equal(geometry(seeded[name]), geometry(other[name])), name
        # Reproducible: the same seed, the same scene.
        assert np.array_equal(geometry(seeded[name]), geometry(full_bags(0.1, seed=7319)[name])), name
    assert [spec.frames for spec in other.values()] == [4] * len(SEQUENCES)
    assert other['sim_conveyor_50mm_s'].switches[0][0] == 2     # the target switch half-way, as with 30


def test_only_writes_the_sequences_named(tmp_path):
    sim_main(['bags', '--large', '--scale', '0.1', '--frames', '3', '--seed', '7319', '--only', 'sim_conveyor_50mm_s',
              '--out', str(tmp_path)])
    assert [path.name for path in tmp_path.iterdir()] == ['sim_conveyor_50mm_s']
    bag = BagReader(tmp_path / 'sim_conveyor_50mm_s')
    assert bag.topics['/stereo/left/image_rect'].message_count == 3
    with pytest.raises(SystemExit, match='no sequence sim_nowhere'):
        sim_main(['bags', '--large', '--only', 'sim_nowhere', '--out', str(tmp_path)])
    with pytest.raises(SystemExit, match='go with --large'):
        sim_main(['bags', '--seed', '1', '--out', str(tmp_path)])

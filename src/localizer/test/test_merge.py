"""Merging overlapping detections into one per plant; a plant with a crop detection is a crop."""
from __future__ import annotations

import numpy as np
import pytest

from localizer.localize import Detection
from localizer.merge import group_detections, MergeOptions, same_plant_matrix
from weed_common.classes import CROP_LABEL


def detection(box, score: float = 0.8, label: str = 'crabgrass', class_id: int = 0, base=None,
              base_confidence: float = 0.0) -> Detection:
    return Detection(class_id, label, score, tuple(float(v) for v in box), base, base_confidence)


def test_two_overlapping_boxes_of_different_classes_are_one_plant_of_the_higher_score():
    low = detection((10, 10, 50, 50), 0.6, 'crabgrass', 0)
    high = detection((14, 12, 54, 52), 0.9, 'purslane', 3)   # IoU about 0.75
    groups = group_detections([low, high])
    assert len(groups) == 1
    assert groups[0].representative is high and groups[0].merged == (low,)
    assert not groups[0].is_crop


def test_a_weed_box_overlapping_a_crop_box_is_a_crop_and_no_weed():
    weed = detection((10, 10, 50, 50), 0.95, 'crabgrass', 0)
    crop = detection((12, 12, 50, 52), 0.4, CROP_LABEL, 6)
    groups = group_detections([weed, crop])
    assert len(groups) == 1 and groups[0].is_crop
    # Represented by its crop member even though the weed box scored higher: a crop keeps its class.
    assert groups[0].representative is crop and groups[0].merged == (weed,)


def test_separate_boxes_stay_separate_in_input_order():
    boxes = [(0, 0, 20, 20), (30, 0, 50, 20), (0, 30, 20, 50), (18, 18, 38, 38)]   # the last overlaps each a little
    detections = [detection(box, 0.5 + 0.1 * i) for i, box in enumerate(boxes)]
    groups = group_detections(detections)
    assert [g.representative for g in groups] == detections
    assert all(g.merged == () for g in groups)


def test_overlap_chains_merge_transitively():
    a = detection((0, 0, 40, 40), 0.5)
    b = detection((24, 0, 64, 40), 0.7)    # with a: IoU 0.25, cover 0.4: not directly
    c = detection((20, 0, 60, 40), 0.6)    # with a: IoU 0.33; with b: 0.82
    d = detection((40, 0, 80, 40), 0.9)    # with b: IoU 0.43; a: no overlap
    far = detection((200, 0, 240, 40), 0.99)
    matrix = same_plant_matrix([x.box for x in (a, b, c, d)])
    assert not matrix[0, 1] and not matrix[0, 3] and matrix[0, 2] and matrix[2, 1] and matrix[1, 3]
    groups = group_detections([a, b, c, d, far])
    assert len(groups) == 2
    assert groups[0].representative is d and set(groups[0].merged) == {a, b, c}
    assert groups[1].representative is far


def test_a_part_boxed_inside_the_whole_is_merged_by_cover():
    whole = detection((0, 0, 100, 100), 0.7)
    leaf = detection((10, 10, 40, 40), 0.8)   # IoU 0.09, but covered entirely
    edge = detection((90, 90, 130, 130), 0.8)   # covers 1/16 of itself: separate
    groups = group_detections([whole, leaf, edge])
    assert [g.representative for g in groups] == [leaf, edge]
    assert groups[0].merged == (whole,)
    # Thresholds are options: a cover of 1 still merges a box lying fully inside, an IoU of 1 only identical boxes.
    assert len(group_detections([whole, leaf], MergeOptions(iou=1.0, cover=1.0))) == 1
    shifted = detection((50, 0, 150, 100))   # IoU 0.33, cover 0.5
    assert len(group_detections([whole, shifted])) == 1
    assert len(group_detections([whole, shifted], MergeOptions(iou=0.4, cover=0.5))) == 1
    assert len(group_detections([whole, shifted], MergeOptions(iou=0.4, cover=0.6))) == 2


def test_a_crop_anywhere_in_a_chain_makes_the_whole_plant_a_crop():
    crop = detection((0, 0, 40, 40), 0.3, CROP_LABEL, 6)
    bridge = detection((20, 0, 60, 40), 0.8)
    weed = detection((40, 0, 80, 40), 0.9)
    groups = group_detections([weed, bridge, crop])
    assert len(groups) == 1 and groups[0].is_crop and groups[0].representative is crop


def test_degenerate_boxes_and_ties():
    empty = detection((10, 10, 10, 30), 0.9)   # no area: no plant's pair
    box = detection((0, 0, 40, 40), 0.5)
    assert len(group_detections([empty, box])) == 2
    first, second = detection((0, 0, 40, 40), 0.5), detection((1, 1, 41, 41), 0.5)
    assert group_detections([first, second])[0].representative is first   # equal scores: the earlier
    assert group_detections([]) == []
    assert same_plant_matrix([]).shape == (0, 0)
    assert np.array_equal(same_plant_matrix([box.box]), [[True]])


def test_confident_bases_far_apart_keep_overlapping_boxes_apart():
    # A dense stand: a crop seedling's box inside a large weed's box (cover 1), each with its own base.
    weed = detection((0, 0, 100, 100), 0.9, base=(70.0, 30.0), base_confidence=0.8)
    seedling = detection((10, 60, 30, 80), 0.6, CROP_LABEL, 6, base=(20.0, 70.0), base_confidence=0.7)
    groups = group_detections([weed, seedling])
    assert [(g.representative, g.is_crop) for g in groups] == [(weed, False), (seedling, True)]
    # Boxes alone (base_distance 0, or a keypoint too doubtful to count) join them: the weed becomes a crop.
    for options, weed_confidence in ((MergeOptions(base_distance=0.0), 0.8), (MergeOptions(), 0.3),
                                     (MergeOptions(min_base_confidence=0.0), 0.0)):
        doubtful = detection(weed.box, 0.9, base=weed.base, base_confidence=weed_confidence)
        (group,) = group_detections([doubtful, seedling], options)
        assert group.is_crop and group.representative is seedling


def test_boxes_of_one_plant_point_at_one_base_and_are_merged():
    # Within 0.2 of the smaller diagonal (28 px here): one plant, though the boxes are drawn differently.
    whole = detection((0, 0, 60, 60), 0.7, 'crabgrass', 0, base=(30.0, 30.0), base_confidence=0.9)
    part = detection((15, 15, 35, 35), 0.8, 'purslane', 3, base=(34.0, 33.0), base_confidence=0.6)
    (group,) = group_detections([whole, part])
    assert group.representative is part
    far = detection((15, 15, 35, 35), 0.8, 'purslane', 3, base=(20.0, 20.0), base_confidence=0.6)   # 14 px off
    assert len(group_detections([whole, far])) == 2
    assert len(group_detections([whole, far], MergeOptions(base_distance=0.6))) == 1
    # A non-finite keypoint is no keypoint.
    nan = detection((15, 15, 35, 35), 0.8, base=(float('nan'), 20.0), base_confidence=0.9)
    assert len(group_detections([whole, nan])) == 1


@pytest.mark.parametrize('options', [{'iou': 0.0}, {'cover': 0.0}, {'iou': 1.1}, {'cover': 1.5},
                                     {'base_distance': -0.1}, {'min_base_confidence': 1.2}])
def test_invalid_merge_options_are_refused(options):
    with pytest.raises(ValueError, match='merge options'):
        MergeOptions(**options)

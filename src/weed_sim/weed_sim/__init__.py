"""weed_sim: a stereo weed-scene simulator with exact ground truth.

Both views of a rectified stereo pair are rasterised from one 3D scene (ground with
relief, weed plants of six classes, distractors) with a z-buffer, so disparity,
depth, occlusions, instance masks and 3D reference points are exact.
"""

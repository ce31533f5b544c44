# OpenCV StereoSGBM defaults (stereo_depth.sgbm.SgbmConfig), for any node that runs the SGBM backend.
# Disparities in pixels of the matched images.
/**:
  ros__parameters:
    sgbm:
      # Smallest disparity searched (px); 0 for a parallel rectified rig.
      min_disparity: 0
      # Width of the search range (px, positive multiple of 16); columns x < min_disparity + num_disparities are invalid.
      # 128 reaches down to about 0.12 m on the OAK-D-SR (fx 760 px, 20 mm baseline) at 1280x800.
      num_disparities: 128
      # Matched block side (odd, 1..31 px).
      block_size: 5
      # Penalty of a 1 px disparity change between neighbours; 0 = 8 * channels * block_size^2.
      p1: 0
      # Penalty of a larger disparity change (above p1); 0 = 32 * channels * block_size^2.
      p2: 0
      # Margin (%) by which the best matching cost must beat the second best.
      uniqueness_ratio: 10
      # Largest connected blob (px) removed as a speckle; 0 turns the filter off.
      speckle_window_size: 100
      # Largest disparity step (px) inside one connected component.
      speckle_range: 2
      # Clip of the x-derivative prefilter (1..63).
      pre_filter_cap: 63
      # 3way (3 directions, fastest; measured as accurate as sgbm on Cones and Aloe), sgbm (5 directions),
      # hh (8 directions, full-image memory), hh4 (4 directions, full-image memory).
      mode: 3way
      # Also match the right view and drop pixels whose two disparities disagree (occlusions, mismatches).
      lr_check: true
      # Tolerance of the left-right check (px).
      lr_max_diff: 1.0

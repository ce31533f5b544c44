disparity:
  ros__parameters:
    # Disparity estimator: raft (RAFT-Stereo) or sgbm (OpenCV StereoSGBM).
    backend: sgbm
    # RAFT-Stereo weights: our checkpoint or an official .pth (raft backend); empty = the shipped
    # realtime weights trained on simulated scenes (weights/MODEL_CARD.md).
    weights: ''
    # Speed preset (stereo_depth/presets.py; README "Speed presets"): sets processing_scale, sgbm.mode,
    # sgbm.block_size and iterations where those are 0 or empty. '' = the backend's default preset.
    preset: ''
    # RAFT-Stereo update iterations per pair (the paper: 32; realtime weights: 7); 0 = the preset's.
    iterations: 0
    # Torch device for RAFT-Stereo ('cpu', 'cuda', 'cuda:1').
    device: cpu
    # Torch CPU threads for RAFT-Stereo.
    threads: 2
    # Match at this fraction of the input resolution, then scale disparities back to input pixels; 0 = the preset's.
    processing_scale: 0.0
    # Nearest depth to resolve (m); with max_depth_m it sets the SGBM search window when sgbm.num_disparities is 0.
    min_depth_m: 0.2
    # Farthest depth to resolve (m; SGBM): the window starts just below its disparity (anything farther gets
    # no disparity or a wrong one); 0 = no far limit. 0.2-1 m is the OAK-D-SR's working range.
    max_depth_m: 1.0
    # Largest stamp difference of a left/right pair (ms); 0 = exact time (hardware-synchronised cameras).
    sync_tolerance_ms: 0.0
    # Frames per side kept while waiting for a partner.
    sync_queue_size: 4
    sgbm:
      # Smallest disparity searched (px); with num_disparities 0, the larger of this and max_depth_m's.
      min_disparity: 0
      # Search range (px, multiple of 16); 0 = from min_depth_m, fx and the baseline.
      num_disparities: 0
      # Matched block side (odd px); 0 = the preset's.
      block_size: 0
      # Margin (%) by which the best matching cost must beat the second best.
      uniqueness_ratio: 10
      # Largest connected blob (px) removed as a speckle; 0 = no filter.
      speckle_window_size: 100
      # Largest disparity step (px) inside one connected component.
      speckle_range: 2
      # 3way (fastest), sgbm, hh or hh4; '' = the preset's.
      mode: ''
      # Drop pixels whose left and right disparities disagree, where the preset checks; false: never check.
      lr_check: true

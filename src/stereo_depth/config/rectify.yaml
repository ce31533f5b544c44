rectify:
  ros__parameters:
    # Largest stamp difference of a left/right pair (s); 0 = exact stamps, for hardware-synchronised cameras.
    sync_tolerance_s: 0.0
    # Frames per side kept waiting for their partner; older ones are dropped and counted.
    queue_size: 4
    # Resampling of the rectified images: nearest, linear or cubic.
    interpolation: linear

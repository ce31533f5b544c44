live_view:
  ros__parameters:
    # Size of view/annotated relative to the camera image (1 = full size); the labels are drawn at
    # the published size. Half size keeps a 1280x800 camera under 1 MB a frame for a viewer on the
    # network.
    scale: 0.5
    # Newest left images kept waiting for their targets, which come some stages later (on the robot
    # at most 2 frames are inside the pipeline).
    images_kept: 8

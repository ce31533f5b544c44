frame_gate:
  ros__parameters:
    # Frames admitted into the pipeline and not yet out of it (0 = no limit: every complete capture
    # passes, a lossless replay). 2 lets the detector and disparity work on the next frame while WLS
    # and the localizer finish one (with wait_for_first_stages); 1 admits a frame only once the one
    # before is out.
    max_in_flight: 2
    # Admit a frame only once the detector (detections) and the disparity node (stereo/disparity)
    # have put out every frame admitted before it, so that both work on the same frame (they keep
    # only their newest input). A lossless replay, whose reliable queues keep every frame, need not
    # wait.
    wait_for_first_stages: true
    # Complete captures held, oldest first, while the pipeline has no room; each goes in as room is
    # made, and one beyond this many is dropped. 0 = none: a capture that finds the pipeline full is
    # dropped (the robot: a frame that waited would be stale); a lossless replay waits instead.
    max_waiting: 0
    # A frame whose targets have not come out after this long (steady clock) no longer counts as in
    # flight, so a frame lost downstream cannot close the gate for good. Longer than a frame's slowest
    # pass (SGBM at 1280x800 on a busy 2-core CPU: about 4.5 s), short enough that a lost frame stops
    # the robot only briefly.
    release_after_s: 10.0
    # With wait_for_first_stages: a frame that the detector or the disparity node has not put out
    # after this long (steady clock; one of them dropped it) no longer holds the next frame back.
    # Longer than the slower of the two takes on a busy CPU.
    first_stages_release_after_s: 5.0
    # Messages per input kept while waiting for the rest of their capture; a capture left
    # incomplete is dropped once a newer one is complete.
    sync_queue_size: 4
    # Subscribe to the camera only once each output has this many subscribers (a replay waits for the
    # slow starters behind the gate: the bag player waits for the gate). 0 = do not wait.
    expect_subscribers:
      left_image: 0
      right_image: 0
      left_info: 0
      right_info: 0
    # Longest wait for expect_subscribers; then the gate subscribes anyway, warning which outputs
    # have fewer.
    wait_for_subscribers_s: 60.0

frame_gate:
  ros__parameters:
    # Frames admitted into the pipeline and not yet out of it (0 = no limit: every complete capture
    # passes, a lossless replay). 1 suits a CPU whose stages share two cores; more lets the stages
    # work on different frames at once on a bigger machine.
    max_in_flight: 1
    # Complete captures held, oldest first, while max_in_flight frames are in the pipeline; each goes
    # in as a frame comes out, and one beyond this many is dropped. 0 = none: a capture that finds the
    # pipeline full is dropped (the robot: a frame that waited would be stale); a lossless replay
    # waits instead.
    max_waiting: 0
    # A frame whose targets have not come out after this long (steady clock) no longer counts as in
    # flight, so a frame lost downstream cannot close the gate for good. Longer than a frame's slowest
    # pass (SGBM at 1280x800 on a busy 2-core CPU: about 4.5 s), short enough that a lost frame stops
    # the robot only briefly.
    release_after_s: 10.0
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

# Replay QoS: every frame reaches every stage, whatever the CPU load (on the robot and in
# pipeline-bench, without this file, image subscribers keep only the newest frame and the gate
# admits a frame once the detector and the disparity node are free). Three rules make it so:
# - Subscribers are reliable and 10 deep, and the frame gate admits at most 10 frames into the
#   pipeline (max_in_flight): no stage's input queue can then overflow, however slow the stage.
#   Captures that come while 10 are inside wait in the gate (max_waiting) instead of being dropped.
# - The stages' outputs are transient-local and their subscribers take the publishers' durability
#   (best_available: the stages subscribe once a publisher exists, weed_common.synced_inputs): a
#   subscriber that matches a stage after it published a frame (discovery on a loaded machine
#   can take seconds) still gets the frame. The gate's outputs need not be: the gate opens only
#   once they have all their subscribers (expect_subscribers, replay.graph.yaml).
# - The synchronisers (stamp pairing) keep 100 messages per input: a capture's messages wait for
#   each other however far one stage runs ahead of another.
/**:
  ros__parameters:
    sync_queue_size: 100
    qos_overrides:
      /camera/left/image_rect:
        subscription: {reliability: reliable, depth: 10}
      /camera/right/image_rect:
        subscription: {reliability: reliable, depth: 10}
      /camera/left/camera_info:
        subscription: {reliability: reliable, depth: 10}
      /camera/right/camera_info:
        subscription: {reliability: reliable, depth: 10}
      /stereo/left/image_rect:
        subscription: {reliability: reliable, depth: 10}
      /stereo/right/image_rect:
        subscription: {reliability: reliable, depth: 10}
      /stereo/left/camera_info:
        subscription: {reliability: reliable, depth: 10}
      /stereo/right/camera_info:
        subscription: {reliability: reliable, depth: 10}
      /detections:
        publisher: {durability: transient_local, depth: 10}
        subscription: {reliability: reliable, depth: 10, durability: best_available}
      /stereo/disparity:
        publisher: {durability: transient_local, depth: 10}
        subscription: {reliability: reliable, depth: 10, durability: best_available}
      /stereo/disparity_refined:
        publisher: {durability: transient_local, depth: 10}
        subscription: {reliability: reliable, depth: 10, durability: best_available}
      /weeds/targets:
        publisher: {durability: transient_local, depth: 10}
        subscription: {reliability: reliable, depth: 10, durability: best_available}
      /weeds/poses:
        publisher: {durability: transient_local, depth: 10}
      /weeds/markers:
        publisher: {durability: transient_local, depth: 10}
weeds_report:
  ros__parameters:
    annotate_every: 1      # a replay draws every frame (the robot every 10th)
frame_gate:
  ros__parameters:
    max_in_flight: 10
    # The reliable queues keep every frame: the detector and the disparity node need not be free.
    wait_for_first_stages: false
    # Held in memory: a long bag at full resolution that plays much faster than the pipeline runs
    # wants a lower --rate. Beyond this many, captures are dropped and counted (frames dropped (busy)).
    max_waiting: 1000
    # Only a frame that some stage dropped (bad input) stays in flight without targets; a newer
    # frame's targets release it. This is for the last frames of a bag: as long as the player holds
    # for the last frame's targets (--hold, replay.graph.yaml).
    release_after_s: 60.0

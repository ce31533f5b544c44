# Replay QoS for the pipeline's subscribers: every frame is processed (reliable, 10 deep)
# instead of only the newest (the robot's sensor-data default, which drops stale frames).
# The nodes that pair inputs by stamp (WLS refiner, localizer) keep more of each while they
# wait: SGBM finishes a short bag's frames long before the detector does, and a queue of 4
# would push out disparities whose detections are still coming. The frame gate's camera inputs are
# lossless too, and it passes every capture (max_in_flight 0: no limit) instead of admitting one
# frame at a time: without this file (the robot, pipeline-bench) its default, 1, applies.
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
      /stereo/disparity:
        subscription: {reliability: reliable, depth: 10}
      /stereo/disparity_refined:
        subscription: {reliability: reliable, depth: 10}
frame_gate:
  ros__parameters:
    max_in_flight: 0

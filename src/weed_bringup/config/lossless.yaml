# Replay QoS for the pipeline's subscribers: every frame is processed (reliable, 10 deep)
# instead of only the newest (the robot's sensor-data default, which drops stale frames).
/**:
  ros__parameters:
    qos_overrides:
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

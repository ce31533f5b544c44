foxglove_bridge:
  ros__parameters:
    # Address the WebSocket server binds to. 127.0.0.1: this machine only; 0.0.0.0: every network
    # interface (anyone on that network can watch the robot).
    host: 127.0.0.1
    # WebSocket port (Foxglove opens ws://HOST:PORT); 0 = any free port, logged.
    port: 8765
    # Topics served, as TOPIC:TYPE (relative names resolve in the node namespace); one whose type is
    # not installed is left out.
    topics:
      - view/annotated:sensor_msgs/msg/Image
      - weeds/targets:weed_msgs/msg/WeedTargetArray
      - weeds/markers:visualization_msgs/msg/MarkerArray
      - weeds/poses:geometry_msgs/msg/PoseArray
      - laser/state:weed_msgs/msg/LaserState
      - /diagnostics:diagnostic_msgs/msg/DiagnosticArray
      - /tf_static:tf2_msgs/msg/TFMessage
    # Most images (sensor_msgs/Image) sent per second on each image topic; of those that come sooner
    # the newest is sent when its turn comes, the others are dropped (a 640x400 rgb8 image is
    # 0.77 MB).
    max_image_rate_hz: 5.0

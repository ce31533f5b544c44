tf_publisher:
  ros__parameters:
    # YAML with the 4x4 camera-optical-to-laser transform and the two frame names; empty = the
    # package's config/hand_eye.yaml (the localizer node's parameter of the same name).
    hand_eye_file: ''
    # The robot's frame the camera is mounted on (REP-105).
    base_frame: base_link
    camera_mount:
      # The camera optical frame's origin in base_frame (m). EXAMPLE: 0.3 m above base_link's origin;
      # measure your robot's mount.
      xyz: [0.0, 0.0, 0.3]
      # The camera optical frame's orientation in base_frame: roll, pitch, yaw about the fixed x, y, z
      # axes (rad). The default looks straight down (optical z = -z of base_link) with the image's top
      # towards the robot's front (optical x, image right = -y, the robot's right; optical y, image
      # down = -x, towards the rear).
      rpy: [3.141592653589793, 0.0, -1.5707963267948966]

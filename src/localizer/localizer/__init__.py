"""3D localisation of detected weeds: representative depth, aim point, hand-eye transform, tracking.

ROS-free core (`hand_eye`, `target_depth`, `tracking`, `localize`, on the rectified-stereo geometry
of weed_common.stereo) and the localizer node (`node`) on top.
"""

"""3D localisation of detected weeds: representative depth, aim point, hand-eye transform, tracking.

ROS-free core (`geometry`, `hand_eye`, `target_depth`, `tracking`, `localize`) and the
localizer node (`node`) on top.
"""

# Hand-eye calibration: p_laser = matrix @ [p_camera; 1], camera optical frame -> laser frame.
# The laser frame follows the camera's optical convention: z along the beam at zero pan and
# tilt (towards the ground), x right, y down (pan turns about y, tilt about x).
# This file is an EXAMPLE geometry (laser unit 40 mm to the camera's right, 10 mm further from
# the ground, axes parallel): replace it with your robot's calibration (laser_driver's
# laser-camera calibration writes this layout).
parent_frame: laser_link
child_frame: oak_left_camera_optical_frame
matrix:
  - [1.0, 0.0, 0.0, -0.04]
  - [0.0, 1.0, 0.0, 0.0]
  - [0.0, 0.0, 1.0, 0.01]
  - [0.0, 0.0, 0.0, 1.0]

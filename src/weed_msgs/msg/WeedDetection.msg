# One weed found by the detector in the left rectified image.

# Index into the detector's class list (its checkpoint's class names).
uint16 class_id
# Class name, e.g. "crabgrass".
string label
# Detection confidence, 0..1.
float32 score

# Axis-aligned box in left rectified image pixels: x to the right, y down, origin at
# the top-left corner of the top-left pixel; x_max and y_max are exclusive edges.
float32 x_min
float32 y_min
float32 x_max
float32 y_max

# The plant's base (its growing point, where the laser aims) in the same pixel frame, the
# detector's keypoint; base_confidence 0..1 that it is visible there. A detector without a
# keypoint head sends the box centre with base_confidence 0.
float32 base_x
float32 base_y
float32 base_confidence

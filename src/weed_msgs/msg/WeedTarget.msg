# One tracked weed, localised in 3D: what the laser aims at.

# Identity kept across frames by the localizer's tracker (0 is never used).
uint32 track_id
uint16 class_id
string label
# Detection confidence, 0..1.
float32 score

# Box in left rectified image pixels, as in WeedDetection.
float32 x_min
float32 y_min
float32 x_max
float32 y_max

# Representative depth of the plant along the camera's optical axis (z), metres,
# and the spread of the depths it was taken from (robust standard deviation), metres.
float32 depth
float32 depth_spread

# Aim point (the plant's base, its growing point), metres, in the left camera optical frame
# (header.frame_id of the array) and in the laser frame (laser_frame_id of the array).
geometry_msgs/Point position_camera
geometry_msgs/Point position_laser

# How the aim point was found: "keypoint" (the detector's base keypoint, its viewing ray met
# with the local ground), "canopy" (the plant pixels' centroid dropped onto the local ground),
# "flat" (the box centre's ray met with the ground) or "box" (the box centre at the box's median depth).
string aim_method

# Radius of the plant's footprint on the ground around the aim point (to its box's farthest
# corner, at the aim point's depth), metres: a crop's extent for the laser's no-fire zone.
float32 radius

# Velocity of the aim point in the laser frame, metres per second.
geometry_msgs/Vector3 velocity

# Time from the capture of the frame this target was measured in to the publication
# of this message.
builtin_interfaces/Duration age

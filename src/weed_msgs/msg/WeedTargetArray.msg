# The weed targets of one frame.
# header.stamp: capture stamp of the left image they were measured in, unchanged;
# header.frame_id: the left camera optical frame of position_camera.
std_msgs/Header header

# Frame of position_laser and velocity.
string laser_frame_id

# The targets of this frame; track_id identifies each across frames.
WeedTarget[] targets

# The crop plants of this frame, located as targets are: never shot; the laser driver keeps
# its beam crop_margin_m away from each one's radius.
WeedTarget[] crops

# The laser unit's beam as the device itself reports it, one message per transition
# (the laser device simulator publishes it; the driver is not trusted for it).
std_msgs/Header header   # stamp: when the transition happened (ROS/system time); frame_id: laser frame

# true: the beam came on; false: it went off.
bool on

# The axes' angles at the transition, radians, in the laser frame (pan about its y axis, tilt about
# its x axis, as in LaserState); they cannot move while the beam is on.
float32 pan
float32 tilt

# Why it went off ('' when on): duration, stop, disarm, aim, watchdog, ...
string reason

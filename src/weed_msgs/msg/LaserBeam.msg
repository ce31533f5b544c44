# The laser unit's beam as the device itself reports it, one message per transition
# (the laser device simulator publishes it; the driver is not trusted for it).
std_msgs/Header header   # stamp: when the transition happened (ROS/system time); frame_id: laser frame

# true: the beam came on; false: it went off.
bool on

# The axes' angles at the transition, radians, in the laser frame (pan about its y axis, tilt about
# its x axis, as in LaserState).
float32 pan
float32 tilt

# On only: the axes' constant rates while the beam is on, rad/s (a SWEEP, which moves the beam with
# the bed; 0 for a FIRE, which holds it still): at time t after the on the beam points at
# (pan + pan_rate t, tilt + tilt_rate t), until the off.
float32 pan_rate
float32 tilt_rate

# Why it went off ('' when on): duration, stop, disarm, aim, watchdog, ...
string reason

# State of the laser pointing unit as the laser driver knows it.
std_msgs/Header header

# Lifecycle state of the driver node, a lifecycle_msgs/State id
# (1 unconfigured, 2 inactive, 3 active, 4 finalized).
uint8 lifecycle_state
# The device reports itself armed (it may fire when commanded).
bool armed
# The laser diode is on.
bool firing

# Target the unit is pointing at; valid only when has_target is true.
bool has_target
uint32 target_id

# Commanded axis angles, radians, in the laser frame (pan about its y axis, tilt about its x axis).
float32 pan
float32 tilt

# Fault: FAULT_NONE when healthy, otherwise one of the codes below and a readable text.
uint16 FAULT_NONE = 0
uint16 FAULT_LINK_LOST = 1
uint16 FAULT_HEARTBEAT_TIMEOUT = 2
uint16 FAULT_INTERLOCK_OPEN = 3
uint16 FAULT_ESTOP = 4
uint16 FAULT_PROTOCOL = 5
uint16 FAULT_ON_TIME_EXCEEDED = 6
uint16 FAULT_DEVICE = 7
uint16 fault_code
string fault_text

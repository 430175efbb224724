# State of a parallel-jaw gripper.

# Stamp = time of the measurement; frame_id = gripper (TCP) frame.
std_msgs/Header header

# Measured opening, distance between the finger pads (m).
float64 width

# Currently commanded opening (m).
float64 target_width

# True if a finger touches something other than the robot itself.
bool contact

# True while the fingers are moving.
bool moving

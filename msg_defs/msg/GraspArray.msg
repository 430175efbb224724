# A set of grasp candidates from one detection.

# Stamp = time of the source image; frame_id = frame of the detection (each Grasp carries its own header too).
std_msgs/Header header

# Grasp candidates, each with its pose in its own header.frame_id (m, rad).
Grasp[] grasps

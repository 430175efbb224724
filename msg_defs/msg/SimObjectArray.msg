# All objects currently in the simulated scene.

# Stamp = simulation time of the snapshot; frame_id = "world".
std_msgs/Header header

# One entry per object; poses in the world frame (m).
SimObject[] objects

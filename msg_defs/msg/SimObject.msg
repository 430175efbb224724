# One object spawned in the simulated scene.

# Physics-engine body id (pybullet unique id).
int32 body_id

# Value of this object's pixels in the ground-truth instance image (0 = background/none).
uint16 label

# Human-readable object name (e.g. URDF file stem).
string name

# Where the object came from, e.g. "random_urdfs", "primitives", "dir".
string source

# Dataset split the object belongs to: "train", "val" or "test".
string split

# Pose of the object's base frame in the world frame (m, quaternion).
geometry_msgs/Pose pose

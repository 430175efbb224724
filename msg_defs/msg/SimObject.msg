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

# Bounding box of the object in its own base frame (m): min and max corners. With the pose it gives the object's
# footprint on the table (exact for boxes, the bounding box for other shapes); the arm node's OS/OE use it.
geometry_msgs/Point local_aabb_min
geometry_msgs/Point local_aabb_max

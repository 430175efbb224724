"""graspseg_ros: ROS-free library code of the graspseg_ros grasping stack (numpy / torch / opencv only)."""

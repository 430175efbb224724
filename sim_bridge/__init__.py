"""PyBullet simulation bridge for graspseg_ros: robots, trajectories, scenes and cameras."""

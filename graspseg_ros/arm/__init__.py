"""Arm kinematics, trajectories and pick planning (Pinocchio)."""

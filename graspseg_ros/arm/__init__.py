"""The arm: robot descriptions, kinematics (Pinocchio), trajectories, pick planning and the pick sequence."""

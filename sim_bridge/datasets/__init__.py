"""Synthetic training and test data made in the pybullet sim."""

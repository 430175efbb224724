"""Grasp-to-object assignment and the choice of the grasp to execute."""

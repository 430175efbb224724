"""The library's I/O protocols implemented in-process over `sim_bridge.simulation.Simulation` (no ROS): the same
sequences the nodes run, stepped deterministically, for fast tests and benchmarks."""

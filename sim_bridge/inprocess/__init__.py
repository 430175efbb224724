"""The library's I/O protocols implemented in-process over `sim_bridge.simulation.Simulation` (no ROS): the same
sequences the nodes run, stepped deterministically, for fast tests and benchmarks.

`arm`: the pick sequence's arm I/O; `camera`: captures as the sim node stamps them; `grasps`: grasps as the nodes'
messages carry them; `world`, `declutter_arm`, `perception`, `alignment`: the declutter task's world, arm,
perception source and view aligner; `task`: one declutter run over all of them (`task.run_in_process`,
``graspseg-bench-declutter --in-process``).
"""

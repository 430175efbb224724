"""Benchmark commands of graspseg_ros (installed as `graspseg_benchmarks`)."""

"""graspseg-launch: start a graph of node processes from a YAML file."""

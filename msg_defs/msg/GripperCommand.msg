# Command for a parallel-jaw gripper.

# Target opening, distance between the finger pads (m).
float64 width

# Force limit per finger (N).
float64 max_effort

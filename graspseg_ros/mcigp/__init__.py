"""MCIGP: monozone view alignment and instance-specific grasp detection."""

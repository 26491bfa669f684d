"""From frames to servos: the rig map (rad ↔ ticks), safety, the fixed-rate stream, bus faults,
signals and shutdown, recordings."""

"""regrind-scene: write the task-hand scene MJCF (hand on a 6-DoF wrist + object + table)."""

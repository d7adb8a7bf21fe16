"""Training: run configs, the jitted and host-driven loops, checkpoints, metrics."""

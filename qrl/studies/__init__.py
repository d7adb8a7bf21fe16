"""Studies of the circuits: the gradient-variance (barren plateau) study."""

"""Neural networks: observation encoders for the hybrid model and classical Q-networks."""

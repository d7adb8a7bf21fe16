"""qrl: hybrid quantum-classical reinforcement learning in JAX."""

__version__ = "0.1.0"

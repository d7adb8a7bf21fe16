"""Gradients of circuit readouts: the adjoint sweep, the parameter-shift rule, and N-shot
readouts with shift-rule gradients on shots."""

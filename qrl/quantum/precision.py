"""The precision of every contraction in the simulator: full float32, on any backend.

XLA on NVIDIA GPUs runs float32 matmuls in TF32 by default (about 1e-3 relative error per
product), which would break agreement with Cirq and between the gradient methods; every
dot, einsum, tensordot and matmul under qrl/quantum passes `precision=HIGHEST`
(tests/test_precision.py checks the traced programs). The networks in qrl/models keep the
platform's default.
"""

from __future__ import annotations

import jax

HIGHEST = jax.lax.Precision.HIGHEST

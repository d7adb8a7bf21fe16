"""Compile time of a network's init: Flax's glorot_uniform against qrl's flat draw.

    python -m benchmarks.init_compile

For each encoder (the paper's and the released conv encoders, the Nature CNN) prints one
JSON line: the seconds to compile `jax.jit(module.init)` with each initializer (fresh
programs, no compilation cache) and whether the two give the same parameters bit for bit.
"""

from __future__ import annotations

import json
import time

import flax.linen as nn
import jax
import numpy as np

from benchmarks.simulator import machine
from qrl.models.classical import make_classical
from qrl.models.encoders import make_encoder

ENCODERS = {
    "conv-paper": make_encoder("conv", "paper", (84, 84, 4), 72),
    "conv-released": make_encoder("conv", "released", (84, 84, 4), 48),
    "nature": make_classical("nature", (84, 84, 4), 4),
}


def compile_seconds(module: nn.Module, obs: np.ndarray) -> tuple[float, dict]:
    """(seconds to compile init, the parameters it draws)."""
    key = jax.random.key(0)
    t = time.perf_counter()
    compiled = jax.jit(module.init).lower(key, obs).compile()
    seconds = time.perf_counter() - t
    return seconds, compiled(key, obs)


def main() -> None:
    jax.config.update("jax_enable_compilation_cache", False)
    obs = np.zeros((1, 84, 84, 4), np.uint8)
    for name, module in ENCODERS.items():
        flat_s, flat = compile_seconds(module, obs)
        keras_s, ref = compile_seconds(module.clone(kernel_init=nn.initializers.glorot_uniform()),
                                       obs)
        same = all(jax.tree.leaves(jax.tree.map(np.array_equal, flat, ref)))
        print(json.dumps({"encoder": name, "flax_glorot_s": round(keras_s, 2),
                          "flat_glorot_s": round(flat_s, 2), "ratio": round(keras_s / flat_s, 1),
                          "same_params": same, "machine": machine()}))


if __name__ == "__main__":
    main()

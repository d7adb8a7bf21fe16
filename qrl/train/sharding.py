"""Spread the seed axis of a run's state over the machine's devices (several GPUs)."""

from __future__ import annotations

from typing import Any

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec


def seed_sharding(seeds: int) -> NamedSharding | None:
    """A sharding of a leading seed axis over all devices, if they divide the seeds evenly."""
    devices = jax.devices()
    if len(devices) <= 1 or seeds % len(devices):
        return None
    return NamedSharding(Mesh(np.asarray(devices), ("seeds",)), PartitionSpec("seeds"))


def shard_seeds(tree: Any, seeds: int) -> Any:
    """Place every leaf (leading axis = seeds) split across devices; a no-op on one device."""
    sharding = seed_sharding(seeds)
    if sharding is None:
        return tree
    return jax.tree.map(lambda x: jax.device_put(x, sharding), tree)

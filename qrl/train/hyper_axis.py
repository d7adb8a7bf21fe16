"""Hyper-parameters as a vmapped axis: a run's seed axis widened to (value, seed) pairs.

`--lr 1e-3 3e-4 --reward-scale 1 10 --seeds 5` trains 2 x 2 x 5 = 20 pairs in one process.
Pair k has value index k // seeds (learning rates outer, reward scales inner) and seed
k % seeds: its key, network init, envs (JAX loop) and evaluation keys are those of seed
k % seeds of a run of that value alone. The values live in each pair's optimizer state,
set where the agent builds it (`make_agent`'s `init(key, pair)`, `make_optimizer(traced=True,
pair=...)`), so one jitted update serves every pair. A run without a grid
(`RunConfig.grid_learning_rate` and `grid_reward_scale` empty) has pairs = seeds and
today's state layout, bit for bit.
"""

from __future__ import annotations

from typing import Any

import jax.numpy as jnp
import numpy as np


def has_grid(config: Any) -> bool:
    """True if the run trains a hyper-parameter grid (values traced per pair)."""
    return bool(config.grid_learning_rate or config.grid_reward_scale)


def grid_values(config: Any) -> list[tuple[float, float]]:
    """(learning rate, reward scale) of each value index, learning rates outer."""
    ppo = getattr(config, "algo", "dqn") == "ppo"  # PPOConfig: lr, no reward scale
    lrs = config.grid_learning_rate or (config.agent.lr if ppo else config.agent.learning_rate,)
    scales = config.grid_reward_scale or (1.0 if ppo else config.agent.reward_scale,)
    return [(float(lr), float(rs)) for lr in lrs for rs in scales]


def pair_count(config: Any) -> int:
    """Length of the run's vmapped axis: values x seeds (seeds without a grid)."""
    return len(grid_values(config)) * config.seeds if has_grid(config) else config.seeds


def pair_seeds(config: Any) -> np.ndarray:
    """The seed index of each pair: k % seeds."""
    return np.arange(pair_count(config)) % config.seeds


def grid_rows(config: Any) -> list[dict[str, Any]]:
    """For config.json: each pair's index, learning rate, reward scale and seed index."""
    values = grid_values(config)
    return [{"pair": k, "lr": values[k // config.seeds][0],
             "reward_scale": values[k // config.seeds][1], "seed": k % config.seeds}
            for k in range(pair_count(config))]


def pair_hypers(config: Any) -> tuple[jnp.ndarray, jnp.ndarray]:
    """[pairs] learning rates and reward scales (float32), pair by pair."""
    values = grid_values(config)
    rows = [values[k // config.seeds] for k in range(pair_count(config))]
    return (jnp.asarray([r[0] for r in rows], jnp.float32),
            jnp.asarray([r[1] for r in rows], jnp.float32))

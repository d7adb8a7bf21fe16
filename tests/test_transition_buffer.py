"""Tests for the generic ring replay buffer (qrl.agents.transition_buffer)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.agents import transition_buffer as tb
from qrl.agents.transition_buffer import Transition


def _example(obs_dim: int = 4) -> Transition:
    return Transition(
        obs=jnp.zeros(obs_dim, jnp.float32),
        action=jnp.zeros((), jnp.int32),
        reward=jnp.zeros((), jnp.float32),
        next_obs=jnp.zeros(obs_dim, jnp.float32),
        terminated=jnp.zeros((), bool),
        truncated=jnp.zeros((), bool),
    )


def _batch(ids, obs_dim: int = 4) -> Transition:
    """Transitions whose every field is a function of its id (so rows can be checked)."""
    ids = np.asarray(ids)
    return Transition(
        obs=jnp.asarray(np.repeat(ids[:, None], obs_dim, 1), jnp.float32),
        action=jnp.asarray(ids % 3, jnp.int32),
        reward=jnp.asarray(ids * 0.5, jnp.float32),
        next_obs=jnp.asarray(np.repeat(ids[:, None] + 1000, obs_dim, 1), jnp.float32),
        terminated=jnp.asarray(ids % 2 == 0),
        truncated=jnp.asarray(ids % 5 == 0),
    )


def _check_rows(batch: Transition) -> np.ndarray:
    """Assert every sampled row is internally consistent; return the row ids."""
    ids = np.asarray(batch.obs[:, 0]).astype(int)
    np.testing.assert_array_equal(np.asarray(batch.obs), np.repeat(ids[:, None], 4, 1))
    np.testing.assert_array_equal(np.asarray(batch.next_obs)[:, 0], ids + 1000)
    np.testing.assert_array_equal(np.asarray(batch.action), ids % 3)
    np.testing.assert_allclose(np.asarray(batch.reward), ids * 0.5)
    np.testing.assert_array_equal(np.asarray(batch.terminated), ids % 2 == 0)
    np.testing.assert_array_equal(np.asarray(batch.truncated), ids % 5 == 0)
    return ids


def test_add_parallel_envs_and_wrap_around():
    state = tb.init(5, _example())
    add = jax.jit(tb.add)
    state = add(state, _batch([1, 2, 3]))
    assert int(state.pos) == 3 and int(state.size) == 3
    state = add(state, _batch([4, 5, 6]))
    assert int(state.pos) == 1 and int(state.size) == 5
    # ring reference: slots 0..4 get 1,2,3,4,5 then 6 overwrites slot 0
    np.testing.assert_array_equal(np.asarray(state.data.obs[:, 0]), [6, 2, 3, 4, 5])
    np.testing.assert_array_equal(np.asarray(state.data.action), np.array([6, 2, 3, 4, 5]) % 3)


def test_sample_only_filled_part_and_uniform():
    state = tb.init(100, _example())
    state = tb.add(state, _batch(np.arange(1, 8)))
    batch = jax.jit(tb.sample, static_argnums=2)(state, jax.random.key(0), 2000)
    ids = _check_rows(batch)
    assert set(ids.tolist()) == set(range(1, 8))  # never an empty (zero) slot, all filled ones
    counts = np.bincount(ids, minlength=8)[1:]
    assert counts.min() > 2000 / 7 * 0.75  # roughly uniform


def test_can_sample():
    state = tb.init(10, _example())
    assert not bool(tb.can_sample(state, 1))
    state = tb.add(state, _batch([1, 2, 3]))
    assert bool(tb.can_sample(state, 3)) and not bool(tb.can_sample(state, 4))


def test_vmap_over_seeds_independent_buffers():
    seeds = 3
    states = jax.vmap(lambda _: tb.init(8, _example()))(jnp.arange(seeds))
    data = [_batch(np.arange(2) + 10 * (s + 1)) for s in range(seeds)]
    stacked = jax.tree_util.tree_map(lambda *x: jnp.stack(x), *data)  # leaves [S, E=2, ...]
    states = jax.jit(jax.vmap(tb.add))(states, stacked)
    np.testing.assert_array_equal(np.asarray(states.size), [2, 2, 2])
    keys = jax.random.split(jax.random.key(1), seeds)
    batch = jax.jit(jax.vmap(tb.sample, (0, 0, None)), static_argnums=2)(states, keys, 200)
    for s in range(seeds):
        ids = _check_rows(jax.tree_util.tree_map(lambda x, s=s: x[s], batch))
        assert set(ids.tolist()) == {10 * (s + 1), 10 * (s + 1) + 1}


def test_bad_input_raises_clear_errors():
    state = tb.init(4, _example())
    with pytest.raises(ValueError, match="leading axis"):
        tb.add(state, _example())  # no E axis
    with pytest.raises(ValueError, match="exceed capacity"):
        tb.add(state, _batch(np.arange(5)))
    with pytest.raises(ValueError, match="capacity"):
        tb.init(0, _example())

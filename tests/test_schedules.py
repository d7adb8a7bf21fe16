"""Tests for epsilon schedules and epsilon-greedy action choice (qrl.agents.schedules)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.agents import DDQNConfig
from qrl.agents.schedules import (
    epsilon_from_config,
    epsilon_greedy,
    linear_epsilon,
    multiplicative_epsilon,
)


def test_linear_epsilon_values():
    values = [float(linear_epsilon(s, 1.0, 0.02, 500_000)) for s in (0, 250_000, 500_000, 10**6)]
    np.testing.assert_allclose(values, [1.0, 0.51, 0.02, 0.02], rtol=1e-6)


def test_multiplicative_epsilon_values():
    def eps(n):
        return float(multiplicative_epsilon(n, 1.0, 0.99, 0.01))

    assert eps(0) == 1.0
    assert eps(1) == pytest.approx(0.99)
    assert eps(10) == pytest.approx(0.99**10, rel=1e-5)
    assert eps(458) == pytest.approx(0.99**458, rel=1e-4) and eps(458) > 0.01  # last above
    assert eps(459) == pytest.approx(0.01) and eps(5000) == pytest.approx(0.01)


def test_epsilon_from_config():
    paper, released = DDQNConfig(), DDQNConfig.released()
    assert float(epsilon_from_config(paper, 10**6, 2)) == pytest.approx(0.99**2)
    assert float(epsilon_from_config(released, 250_000, 99)) == pytest.approx(0.51)


def _actions(q, epsilon, n_valid=None, count=4000):
    keys = jax.random.split(jax.random.key(0), count)
    pick = jax.jit(jax.vmap(lambda k: epsilon_greedy(k, q, epsilon, n_valid)))
    return np.asarray(pick(keys))


def test_epsilon_greedy_greedy_and_random():
    q = jnp.array([0.1, 0.5, -1.0, 0.3])
    assert set(_actions(q, 0.0, count=50).tolist()) == {1}
    random = _actions(q, 1.0)
    counts = np.bincount(random, minlength=4)
    assert counts.min() > 4000 / 4 * 0.85  # uniform over all 4
    mixed = _actions(q, 0.5)
    assert np.mean(mixed == 1) == pytest.approx(0.5 + 0.5 / 4, abs=0.03)


def test_epsilon_greedy_restricted_to_first_actions():
    q = jnp.array([0.1, 0.2, 9.0, 0.3])  # the best action lies outside the first two
    assert set(_actions(q, 0.0, 2, count=50).tolist()) == {1}
    assert set(_actions(q, 1.0, 2).tolist()) == {0, 1}
    with pytest.raises(ValueError, match="n_valid_actions"):
        epsilon_greedy(jax.random.key(0), q, 0.1, 5)

"""Pure-JAX environments (gymnax): CartPole-v1 and MinAtar Breakout, jit/scan/vmap-able.

`make_jax_env(name)` returns a `JaxEnv` and its gymnax params. `JaxEnv.step` auto-resets a
finished episode but also hands back the true last observation (`JaxStep.next_obs`) so
that a truncated transition can bootstrap from it, keeps `terminated` (a natural end: the pole
fell, the ball was missed) apart from `truncated` (the step limit in
`params.max_steps_in_episode`: 500 for CartPole-v1, 1000 for MinAtar), and reports the
return and length of each finished episode so a jitted loop can log them.
Both flags can be True at once (the pole falls on the last allowed step); a learner should
then treat the transition as terminal.

gymnax 1.0.1 notes: its own `step` returns six values (obs, state, reward, terminated,
truncated, info) with the final observation in `info`; this wrapper instead calls
`step_env` / `reset_env` directly and computes truncation with `is_truncated`.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
from flax import struct

from qrl.errors import ConfigError

JAX_ENVS: dict[str, str] = {
    "cartpole-v1": "CartPole-v1",
    "cartpole": "CartPole-v1",
    "breakout-minatar": "Breakout-MinAtar",
    "minatar-breakout": "Breakout-MinAtar",
}
"""Accepted (lower-case) names -> gymnax environment ids."""

_SHAPES: dict[str, tuple[int, ...]] = {"CartPole-v1": (4,), "Breakout-MinAtar": (10, 10, 4)}
_ACTIONS: dict[str, int] = {"CartPole-v1": 2, "Breakout-MinAtar": 3}


def env_id(name: str) -> str:
    """The gymnax id of a name such as 'CartPole-v1', 'cartpole' or 'Breakout-MinAtar'."""
    gid = JAX_ENVS.get(name.strip().lower()) if isinstance(name, str) else None
    if gid is None:
        valid = ", ".join(sorted(set(JAX_ENVS.values())))
        raise ConfigError(f"unknown JAX environment {name!r}; valid names: {valid}")
    return gid


def observation_shape(name: str) -> tuple[int, ...]:
    """Shape of one observation of the named env."""
    return _SHAPES[env_id(name)]


def n_actions(name: str) -> int:
    """Number of discrete actions of the named env."""
    return _ACTIONS[env_id(name)]


@struct.dataclass
class JaxEnvState:
    """A gymnax env state plus the running return and length of the current episode."""

    env_state: Any
    episode_return: jax.Array
    episode_length: jax.Array


class JaxStep(NamedTuple):
    """One step of a `JaxEnv` (a pytree; leaves batched like the env)."""

    next_obs: jax.Array  # what the action led to (the true last obs when an episode ended)
    obs: jax.Array  # what the agent sees next (a reset observation when an episode ended)
    state: JaxEnvState
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    done: jax.Array  # terminated | truncated
    episode_return: jax.Array  # of the finished episode, 0 where not done
    episode_length: jax.Array


@dataclass(frozen=True, eq=False)
class JaxEnv:
    """Functional auto-resetting wrapper around one gymnax environment."""

    name: str
    env: Any
    default_params: Any

    @property
    def n_actions(self) -> int:
        """Number of discrete actions."""
        return _ACTIONS[self.name]

    @property
    def observation_shape(self) -> tuple[int, ...]:
        """Shape of one observation."""
        return _SHAPES[self.name]

    def reset(self, key: jax.Array, params: Any = None) -> tuple[jax.Array, JaxEnvState]:
        """Start an episode: (obs, state)."""
        params = self.default_params if params is None else params
        obs, env_state = self.env.reset_env(key, params)
        env_state = _strong(env_state)
        state = JaxEnvState(env_state, jnp.zeros((), jnp.float32), jnp.zeros((), jnp.int32))
        return obs.astype(jnp.float32), state

    def step(
        self, key: jax.Array, state: JaxEnvState, action: jax.Array, params: Any = None
    ) -> JaxStep:
        """One step with autoreset: a `JaxStep` (see its fields)."""
        params = self.default_params if params is None else params
        key_step, key_reset = jax.random.split(key)
        next_obs, env_state, reward, terminated, _ = self.env.step_env(
            key_step, state.env_state, action, params
        )
        env_state = _strong(env_state)
        terminated = jnp.asarray(terminated, bool)
        truncated = jnp.asarray(self.env.is_truncated(env_state, params), bool)
        done = terminated | truncated
        reward = jnp.asarray(reward, jnp.float32)
        ret = state.episode_return + reward
        length = state.episode_length + 1
        reset_obs, reset_state = self.env.reset_env(key_reset, params)
        reset_state = _strong(reset_state)
        new_env_state = jax.tree.map(lambda r, s: jnp.where(done, r, s), reset_state, env_state)
        next_obs = next_obs.astype(jnp.float32)
        obs = jnp.where(done, reset_obs.astype(jnp.float32), next_obs)
        new_state = JaxEnvState(
            env_state=new_env_state,
            episode_return=jnp.where(done, 0.0, ret),
            episode_length=jnp.where(done, 0, length),
        )
        return JaxStep(next_obs, obs, new_state, reward, terminated, truncated, done,
                       jnp.where(done, ret, 0.0), jnp.where(done, length, 0))


def _strong(tree: Any) -> Any:
    """Turn Python scalars / weak-typed leaves into strongly typed arrays (stable scan carry)."""

    return jax.tree.map(lambda x: jnp.asarray(x, dtype=jnp.asarray(x).dtype), tree)


def make_jax_env(name: str, max_steps: int | None = None) -> tuple[JaxEnv, Any]:
    """(env, env_params) for a gymnax env; `max_steps` overrides the episode step limit."""
    import gymnax

    gid = env_id(name)
    if max_steps is not None and (not isinstance(max_steps, int) or max_steps < 1):
        raise ValueError(f"max_steps must be a positive integer or None, got {max_steps!r}")
    env, params = gymnax.make(gid)
    if max_steps is not None:
        params = params.replace(max_steps_in_episode=max_steps)
    return JaxEnv(gid, env, params), params

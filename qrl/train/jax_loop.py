"""Stepping JAX environments (gymnax CartPole, MinAtar): chunks of `lax.scan`, vmapped over
seeds, each seed with its own key, envs and agent; the run itself is `driver.drive`."""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qrl.agents.dqn import AgentState, make_agent, reset_stats, stats_means
from qrl.agents.transition_buffer import Transition
from qrl.envs.jax_envs import JaxEnvState, make_jax_env
from qrl.models.qnetwork import make_q_network
from qrl.train.bookkeeping import diverged_seeds
from qrl.train.config import RunConfig
from qrl.train.driver import Advance, Episode, drive
from qrl.train.hyper_axis import has_grid, pair_hypers, pair_seeds
from qrl.train.sharding import shard_seeds


@struct.dataclass
class SeedState:
    """One seed's whole training state (the scan carry; checkpointed as is)."""

    agent: AgentState
    env_state: JaxEnvState
    obs: jax.Array
    first: jax.Array  # [E] obs starts an episode
    episodes: jax.Array  # int32 finished episodes


def seed_keys(config: RunConfig) -> jax.Array:
    """One independent key per seed (per pair of a grid: its seed's key, hyper_axis.py)."""
    base = jax.random.PRNGKey(config.seed)
    return jax.vmap(lambda k: jax.random.fold_in(base, k))(jnp.asarray(pair_seeds(config)))


def eval_keys(config: RunConfig, seed: int) -> jax.Array:
    """Each pair's evaluation key: its seed's key of a run without a grid."""
    keys = jax.random.split(jax.random.PRNGKey(seed), config.seeds)
    return keys if not has_grid(config) else keys[pair_seeds(config)]


def init_pairs(init: Any, config: RunConfig) -> Any:
    """`init(key)` over the run's pairs; with a grid `init(key, (lr, reward scale))`, each
    pair's values (the agent starts its optimizer state from them, make_optimizer)."""
    if not has_grid(config):
        return jax.jit(jax.vmap(init))(seed_keys(config))

    def one(key: jax.Array, lr: jax.Array, scale: jax.Array) -> Any:
        return init(key, (lr, scale))

    return jax.jit(jax.vmap(one))(seed_keys(config), *pair_hypers(config))


class JaxStepper:
    """`advance` and `evaluate` of a gymnax env run (see `driver.Stepper`)."""

    def __init__(self, config: RunConfig) -> None:
        self.config, E = config, config.env.num_envs
        env, env_params = make_jax_env(config.env.name, config.env.max_episode_steps)
        net = make_q_network(config.model, env.observation_shape, env.n_actions)
        self.agent = agent = make_agent(config.agent, net, env.observation_shape, E,
                                        traced=has_grid(config))
        env_step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
        env_reset = jax.vmap(env.reset, in_axes=(0, None))

        def init(key: jax.Array, pair: Any = None) -> SeedState:
            k_env, key = jax.random.split(key)
            obs, env_state = env_reset(jax.random.split(k_env, E), env_params)
            return SeedState(agent.init(key, pair), env_state, obs, jnp.ones(E, bool),
                             jnp.zeros((), jnp.int32))

        def one_step(s: SeedState, t: jax.Array) -> tuple[SeedState, dict]:
            """Vector step t + 1: act, step the envs, store, learn what is due."""
            key, k_act, k_env = jax.random.split(s.agent.key, 3)
            eps = agent.epsilon(t * E, s.episodes)
            actions = agent.act(s.agent.train.params, k_act, s.obs, eps)
            ts = env_step(jax.random.split(k_env, E), s.env_state, actions, env_params)
            batch = Transition(s.obs, actions, ts.reward, ts.next_obs, ts.terminated,
                               ts.truncated)
            a = agent.observe(s.agent.replace(key=key), batch, s.first, jnp.ones(E, bool))
            a = agent.learn(a, t + 1)
            ended = ts.done.any()
            out = {"done": ts.done, "return": ts.episode_return,
                   "length": ts.episode_length, "epsilon": eps, "stats": a.stats}
            a = a.replace(stats=reset_stats(a.stats, ended))
            episodes = s.episodes + ts.done.sum().astype(jnp.int32)
            return SeedState(a, ts.state, ts.obs, ts.done, episodes), out

        def chunk(s: SeedState, step: jax.Array, n: jax.Array):
            """`n` <= chunk_steps vector steps from `step` (the rest of the scan idles)."""
            idle = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype),
                                jax.eval_shape(one_step, s, step)[1])

            def body(c, i):
                return jax.lax.cond(i < n, one_step, lambda c, _: (c, idle), c, step + i)

            return jax.lax.scan(body, s, jnp.arange(config.chunk_steps))

        max_steps = min(config.eval_max_steps, int(getattr(
            env_params, "max_steps_in_episode", config.eval_max_steps)))
        n_eval = config.eval_episodes

        def evaluate(params: Any, key: jax.Array) -> jax.Array:
            k_reset, key = jax.random.split(key)
            obs, state = env_reset(jax.random.split(k_reset, n_eval), env_params)

            def step(c, _):
                obs, state, key, ret, over = c
                key, k_act, k_env = jax.random.split(key, 3)
                ts = env_step(jax.random.split(k_env, n_eval), state,
                              agent.greedy(params, k_act, obs), env_params)
                ret = ret + jnp.where(over, 0.0, ts.reward)  # unfinished episodes count
                return (ts.obs, ts.state, key, ret, over | ts.done), None

            init_c = (obs, state, key, jnp.zeros(n_eval), jnp.zeros(n_eval, bool))
            return jax.lax.scan(step, init_c, None, length=max_steps)[0][3]

        self._chunk = jax.jit(jax.vmap(chunk, in_axes=(0, None, None)))
        self._evaluate = jax.jit(jax.vmap(evaluate))
        self.state = shard_seeds(init_pairs(init, config), config.pairs)

    def advance(self, step: int, n: int) -> Advance:
        state, outs = self._chunk(self.state, jnp.int32(step), jnp.int32(n))
        outs = jax.device_get(outs)
        bad = diverged_seeds(outs["stats"].loss, state.agent.train.params)
        self.state = state
        return Advance(_episodes(outs, step, n), bad)

    def evaluate(self, seed: int) -> np.ndarray:
        return np.asarray(self._evaluate(self.state.agent.train.params,
                                         eval_keys(self.config, seed)))

    def save_meta(self) -> dict[str, Any]:
        return {}

    def restore(self, state: Any, meta: dict[str, Any]) -> None:
        self.state = shard_seeds(state, self.config.pairs)


def _episodes(outs: dict, step: int, n: int) -> list[Episode]:
    """The finished episodes of a chunk's outputs ([S, chunk_steps, ...]), seed by seed."""
    done = outs["done"][:, :n]
    found = []
    for k in range(done.shape[0]):
        for t, e in zip(*np.nonzero(done[k]), strict=True):
            stats = jax.tree.map(lambda x, k=k, t=t: x[k, t], outs["stats"])
            found.append(Episode(k, step + int(t) + 1, float(outs["return"][k, t, e]),
                                 int(outs["length"][k, t, e]), float(outs["epsilon"][k, t]),
                                 stats_means(stats)))
    return found


def train_jax(config: RunConfig, out: Path, resume: bool = False,
              stop_after_steps: int | None = None,
              stop_after_chunks: int | None = None,
              from_step: int | None = None,
              verified_step: int | None = None) -> dict[str, Any]:
    """Run (or resume) a JAX-env training run into `out`; returns results.json's content."""
    if stop_after_chunks is not None:
        stop_after_steps = stop_after_chunks * config.chunk_steps
    return drive(config, out, JaxStepper(config), resume, stop_after_steps, from_step,
                 verified_step)

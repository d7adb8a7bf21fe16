"""The Double DQN agent (PureJaxRL style): `make_agent(...)` builds, once from the config,
an `Agent` of pure functions that both training loops use:

    init(key) -> AgentState                       networks, optimiser, replay buffer, key
    act(params, key, obs[E, ...], epsilon) -> a[E]  epsilon-greedy actions
    observe(state, batch, first, valid) -> state  store one vector step (`Buffer.add`)
    learn(state, step) -> state                   the updates due after vector step `step`
    greedy(params, key, obs[N, ...]) -> a[N]       evaluation actions (eval_epsilon)
    draw(state, step) -> Drawn                    `learn`'s batches and keys, drawn ahead
    learn_drawn(train, key, stats, drawn)         `learn`'s updates on them (a select, no cond)

`draw` + `learn_drawn` are `learn` split in two for the host loop's seed-by-seed updates
(`--seed-axis unroll/map`): there a `lax.cond` around the update ran XLA's CPU convolutions
~6x slower, while a vmapped `learn`'s cond becomes a select anyway.

`learn` is gated inside the jitted code: it runs `updates_due(step)` updates (one per
`train_freq` transitions, none before `learning_starts`), each only if the buffer can
sample, and adds each update's TD loss, mean Q(s, a) and learning rate to `state.stats`,
the running sums the loops report (and reset) at each finished episode.
All functions are unbatched (one seed); vmap them over seeds.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import chex
import jax
import jax.numpy as jnp
from flax import struct

from qrl.agents.buffers import Buffer, make_buffer
from qrl.agents.config import DDQNConfig
from qrl.agents.schedules import (
    epsilon_from_config,
    epsilon_greedy,
    max_updates_per_step,
    updates_due,
)
from qrl.agents.transition_buffer import Transition
from qrl.agents.update import TrainState, init_train_state, make_optimizer, make_update

if TYPE_CHECKING:
    from qrl.models.qnetwork import QNetwork


@struct.dataclass
class LearnStats:
    """Sums over the updates since the last reset (the seed's previous finished episode)."""

    loss: jax.Array
    q_mean: jax.Array
    lr: jax.Array
    updates: jax.Array  # int32

    @staticmethod
    def zeros() -> LearnStats:
        z = jnp.zeros((), jnp.float32)
        return LearnStats(z, z, z, jnp.zeros((), jnp.int32))


@struct.dataclass
class AgentState:
    """One seed's learner: train state, replay buffer, key and learning statistics."""

    train: TrainState
    buffer: Any
    key: jax.Array
    stats: LearnStats


@struct.dataclass
class Drawn:
    """What one `learn` call samples, drawn ahead (`Agent.draw`): [most, ...] batches."""

    batches: Transition
    keys: jax.Array  # [most, 2]: the seed's key after each update
    k_shots: jax.Array | None  # [most, 2]: each update's shot key (None: exact readouts)
    due: jax.Array  # [most] bool: which updates run


@dataclass(frozen=True, eq=False)
class Agent:
    """Pure functions of one seed's agent (see the module doc)."""

    config: DDQNConfig
    net: QNetwork
    buffer: Buffer
    num_envs: int
    init: Callable[..., AgentState]  # (key, pair=None): see make_agent
    act: Callable[[Any, jax.Array, jax.Array, jax.Array], jax.Array]
    observe: Callable[[AgentState, Transition, jax.Array, jax.Array], AgentState]
    learn: Callable[[AgentState, jax.Array], AgentState]
    greedy: Callable[[Any, jax.Array, jax.Array], jax.Array]
    draw: Callable[[AgentState, jax.Array], Drawn]
    learn_drawn: Callable[[TrainState, jax.Array, LearnStats, Drawn],
                          tuple[TrainState, jax.Array, LearnStats]]

    def epsilon(self, agent_step: jax.Array, episodes: jax.Array) -> jax.Array:
        """Training epsilon after `agent_step` actions and `episodes` finished episodes."""
        return epsilon_from_config(self.config, agent_step, episodes)


def make_agent(config: DDQNConfig, net: QNetwork, obs_shape: tuple[int, ...],
               num_envs: int, obs_dtype: Any = jnp.float32, traced: bool = False) -> Agent:
    """The Double DQN agent of `net` for `num_envs` envs with observations `obs_shape`;
    `traced`: learning rate and reward scale live in the optimizer state (a grid axis)."""
    cfg, E, obs_shape = config, int(num_envs), tuple(obs_shape)
    buffer = make_buffer(cfg.buffer_size, cfg.batch_size, E, obs_shape, obs_dtype)
    optimizer = make_optimizer(cfg, cfg.frames_per_update(), traced)
    update = make_update(net.apply, optimizer, cfg)
    n_valid = net.n_actions
    shots = getattr(net, "shots", None)  # N-shot readouts: every forward takes a key
    choose = jax.vmap(epsilon_greedy, in_axes=(0, 0, None, None))
    most = max_updates_per_step(E, cfg.train_freq)

    def init(key: jax.Array, pair: tuple[jax.Array, jax.Array] | None = None) -> AgentState:
        """A fresh agent; `pair` (a grid pair's learning rate and reward scale, `traced`
        only): the optimizer state starts from them (make_optimizer)."""
        k_net, key = jax.random.split(key)
        params = net.init(k_net, jnp.zeros((1, *obs_shape), obs_dtype))
        start = optimizer if pair is None else make_optimizer(cfg, cfg.frames_per_update(),
                                                              traced, pair)
        return AgentState(init_train_state(params, start), buffer.init(), key,
                          LearnStats.zeros())

    def act(params: Any, key: jax.Array, obs: jax.Array, epsilon: jax.Array) -> jax.Array:
        chex.assert_rank(obs, len(obs_shape) + 1)
        chex.assert_shape(obs, (None, *obs_shape))
        if shots:  # N-shot Q-values: their own key, so the exact path is unchanged
            key, k_shots = jax.random.split(key)
            q = net.apply(params, obs, k_shots)
        else:
            q = net.apply(params, obs)
        return choose(jax.random.split(key, obs.shape[0]), q, epsilon, n_valid)

    def observe(state: AgentState, batch: Transition, first: jax.Array,
                valid: jax.Array) -> AgentState:
        return state.replace(buffer=buffer.add(state.buffer, batch, first, valid))

    def learn(state: AgentState, step: jax.Array) -> AgentState:
        """The buffer is only read: it stays out of the conditionals' outputs (no copies)."""
        n = updates_due(step, E, cfg.train_freq, cfg.learning_starts)
        ready = buffer.can_sample(state.buffer)

        def one_update(c: tuple) -> tuple:
            train, key, s = c
            if shots:
                key, k, k_shots = jax.random.split(key, 3)
                train, m = update(train, buffer.sample(state.buffer, k), k_shots)
            else:
                key, k = jax.random.split(key)
                train, m = update(train, buffer.sample(state.buffer, k))
            return train, key, LearnStats(s.loss + m["loss"], s.q_mean + m["q_mean"],
                                          s.lr + m["lr"], s.updates + 1)

        c = (state.train, state.key, state.stats)
        for i in range(most):  # unrolled: inside an XLA loop the CPU convs ran 6x slower
            c = jax.lax.cond((i < n) & ready, one_update, lambda c: c, c)
        return state.replace(train=c[0], key=c[1], stats=c[2])

    def draw(state: AgentState, step: jax.Array) -> Drawn:
        """`learn`'s batches and keys, drawn ahead: `learn_drawn(..., draw(s, t))` is
        `learn(s, t)`. For seeds run one by one (host loop, `unroll`/`map`): the batches
        are drawn over all seeds at once from the whole buffer, so no seed's slice of a
        multi-GB replay buffer is ever formed."""
        n = updates_due(step, E, cfg.train_freq, cfg.learning_starts)
        ready = buffer.can_sample(state.buffer)
        key, batches, keys, k_shots = state.key, [], [], []
        for _ in range(most):  # the splits of the updates that run, in learn's order
            if shots:
                key, k, ks = jax.random.split(key, 3)
                k_shots.append(ks)
            else:
                key, k = jax.random.split(key)
            batches.append(buffer.sample(state.buffer, k))
            keys.append(key)
        stack = lambda xs: jax.tree.map(lambda *x: jnp.stack(x), *xs)  # noqa: E731
        return Drawn(stack(batches), jnp.stack(keys), jnp.stack(k_shots) if shots else None,
                     (jnp.arange(most) < n) & ready)

    def learn_drawn(train: TrainState, key: jax.Array, stats: LearnStats,
                    drawn: Drawn) -> tuple[TrainState, jax.Array, LearnStats]:
        """The updates of `drawn` (see `draw`): (train, key, stats) after them. Gated by a
        select, not a `lax.cond`: inside an XLA conditional the CPU convolutions ran ~6x
        slower (nature, one seed, batch 32: 1.0-1.3 s per update against 0.2 s); the host
        loop calls this only when an update is due, so nothing is computed in vain."""

        def one_update(c: tuple, i: int) -> tuple:
            train, _, s = c
            batch = jax.tree.map(lambda x: x[i], drawn.batches)
            if shots:
                train, m = update(train, batch, drawn.k_shots[i])
            else:
                train, m = update(train, batch)
            return train, drawn.keys[i], LearnStats(s.loss + m["loss"], s.q_mean + m["q_mean"],
                                                    s.lr + m["lr"], s.updates + 1)

        c = (train, key, stats)
        for i in range(most):
            done = one_update(c, i)
            c = jax.tree.map(lambda a, b, i=i: jnp.where(drawn.due[i], a, b), done, c)
        return c

    def greedy(params: Any, key: jax.Array, obs: jax.Array) -> jax.Array:
        return act(params, key, obs, jnp.float32(cfg.eval_epsilon))

    return Agent(cfg, net, buffer, E, init, act, observe, learn, greedy, draw, learn_drawn)


def reset_stats(stats: LearnStats, where: jax.Array) -> LearnStats:
    """`stats` zeroed where `where` (a seed's episode just finished)."""
    return jax.tree.map(lambda x: jnp.where(where, jnp.zeros_like(x), x), stats)


def stats_means(stats: LearnStats) -> dict[str, Any]:
    """Host-side td_loss / mean_q / lr: means over the `updates` summed (None if none)."""
    n = int(stats.updates)
    if n == 0:
        return {"td_loss": None, "mean_q": None, "lr": None, "updates": 0}
    return {"td_loss": float(stats.loss) / n, "mean_q": float(stats.q_mean) / n,
            "lr": float(stats.lr) / n, "updates": n}

"""Stepping host environments (Atari via ale-py, gymnasium CartPole): the envs step in
numpy, the agent's act / observe / learn are jitted and run over seeds, each seed with its
own key, buffer and networks; the run itself is `driver.drive`."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from qrl.agents.dqn import make_agent, reset_stats, stats_means
from qrl.agents.schedules import updates_due
from qrl.agents.transition_buffer import Transition
from qrl.envs.common import HostEnv, SavableEnv
from qrl.errors import ConfigError
from qrl.models.qnetwork import make_q_network
from qrl.train.bookkeeping import diverged_seeds
from qrl.train.config import RunConfig
from qrl.train.driver import Advance, Episode, drive
from qrl.train.hyper_axis import has_grid
from qrl.train.jax_loop import init_pairs
from qrl.train.memory import available_bytes, check_fits
from qrl.train.seed_axis import over_seeds, resolve_seed_axis
from qrl.train.sharding import shard_seeds


def make_env(config: RunConfig, copies: int, seed: int) -> HostEnv:
    """Atari games or gymnasium CartPole, `copies` of them (ale-py only for Atari)."""
    if config.env.backend == "atari":
        from qrl.envs.atari import make_atari
        from qrl.envs.atari_python import AtariPyEnv

        kwargs = {}
        if config.env.max_episode_steps:
            kwargs["max_episode_frames"] = config.env.max_episode_steps * config.agent.frame_skip
        if config.env.noop_max != 30:
            kwargs["noop_max"] = config.env.noop_max
        build = AtariPyEnv if config.env.atari_env == "python" else make_atari
        env = build(config.env.name, copies, seed=seed, sticky=config.env.sticky,
                    clip_reward=config.env.clip_reward, frame_skip=config.agent.frame_skip,
                    episodic_life=config.env.episodic_life, serve=config.env.serve,
                    **kwargs)
        if config.env.actions:
            from qrl.envs.action_subset import ActionSubset

            return ActionSubset(env, config.env.actions)
        return env
    from qrl.envs.gymnasium_cartpole import make_cartpole

    return make_cartpole(copies, seed=seed, max_episode_steps=config.env.max_episode_steps or 500)


def split_seeds(x: np.ndarray, seeds: int) -> np.ndarray:
    """[S * E, ...] -> [S, E, ...]."""
    return x.reshape(seeds, -1, *x.shape[1:])


class HostStepper:
    """`advance` and `evaluate` of a host-env run (see `driver.Stepper`)."""

    def __init__(self, config: RunConfig) -> None:
        self.config, S, E = config, config.pairs, config.env.num_envs
        self.env = make_env(config, S * E, config.seed)
        shape = tuple(self.env.observation_shape)
        dtype = jnp.uint8 if config.env.backend == "atari" else jnp.float32
        net = make_q_network(config.model, shape, self.env.n_actions)
        self.agent = agent = make_agent(config.agent, net, shape, E, dtype,
                                        traced=has_grid(config))
        if agent.buffer.kind == "frames":
            try:
                check_fits(config.agent.buffer_size, S, E, available_bytes())
            except ValueError as err:
                raise ConfigError(str(err)) from None

        def act(params, key, obs, eps):
            """Takes only what it needs, so a call never copies the replay buffer."""
            key, k = jax.random.split(key)
            return key, agent.act(params, k, obs, eps)

        def greedy(params, key, obs):
            return agent.greedy(params, key, obs)

        axis = resolve_seed_axis(config.seed_axis, config.model.variant, config.model.qubits)

        def learn(state, step):
            if axis == "vmap":
                return jax.vmap(lambda s: agent.learn(s, step))(state)
            # seed by seed: only the updates go one by one, gated by a select (inside a cond
            # XLA's CPU convs ran ~6x slower); the batches are drawn over all seeds at once
            # from the whole buffer (see Agent.draw)
            drawn = jax.vmap(lambda s: agent.draw(s, step))(state)
            train, key, stats = over_seeds(agent.learn_drawn, axis)(
                state.train, state.key, state.stats, drawn)
            return state.replace(train=train, key=key, stats=stats)

        self._act = jax.jit(jax.vmap(act))
        self._greedy = jax.jit(jax.vmap(greedy))
        self._observe = jax.jit(jax.vmap(agent.observe), donate_argnums=0)
        self._learn = jax.jit(learn, donate_argnums=0)
        # Only the stats go in: a jitted call that takes the whole state copies the replay
        # buffer (5 GB for a 750k-frame Atari buffer, ~3 s and twice the memory per call).
        self._reset_stats = jax.jit(jax.vmap(reset_stats))
        self._cut = jax.jit(jax.vmap(lambda s: s.replace(buffer=agent.buffer.cut(s.buffer))),
                            donate_argnums=0)  # in place: no second copy of the buffer
        self._epsilon = jax.jit(jax.vmap(agent.epsilon, in_axes=(None, 0)))
        self.state = shard_seeds(init_pairs(agent.init, config), S)
        self.obs = self.env.reset()
        self.first = np.ones(S * E, bool)
        self.episodes = np.zeros(S, np.int32)
        self.serve = config.env.serve

    def advance(self, step: int, n: int) -> Advance:
        S, E, cfg = self.config.pairs, self.config.env.num_envs, self.config.agent
        found = Advance()
        for t in range(step + 1, step + n + 1):
            eps = self._epsilon(jnp.int32((t - 1) * E), jnp.asarray(self.episodes))
            obs = jnp.asarray(split_seeds(self.obs, S))
            key, actions = self._act(self.state.train.params, self.state.key, obs, eps)
            self.state = self.state.replace(key=key)
            ts = self.env.step(np.asarray(actions).reshape(-1))
            info = ts.info
            reward, next_obs, term, trunc = (jnp.asarray(split_seeds(x, S)) for x in (
                ts.reward, ts.obs, ts.terminated, ts.truncated))
            # what the env executed: with serve, FIRE after a lost life (else the agent's own)
            done_actions = jnp.asarray(split_seeds(info["action"], S)).astype(actions.dtype) \
                if self.serve else actions
            batch = Transition(obs, done_actions, reward, next_obs, term, trunc)
            self.state = self._observe(self.state, batch,
                                       jnp.asarray(split_seeds(self.first, S)),
                                       jnp.asarray(split_seeds(info["valid"], S)))
            self.obs, self.first = ts.obs, info["first"]
            if updates_due(t, E, cfg.train_freq, cfg.learning_starts):
                self.state = self._learn(self.state, jnp.int32(t))
                found.diverged = diverged_seeds(jax.device_get(self.state.stats.loss),
                                                self.state.train.params)
                if found.diverged:
                    return found
            done = split_seeds(info["episode_done"], S)
            if done.any():
                self._log(found, t, done, info, np.asarray(eps))
        return found

    def _log(self, found: Advance, t: int, done: np.ndarray, info: dict,
             eps: np.ndarray) -> None:
        S = self.config.pairs
        stats = jax.device_get(self.state.stats)
        rets = split_seeds(info["episode_return"], S)
        lens = split_seeds(info["episode_length"], S)
        for k in range(S):
            means = stats_means(jax.tree.map(lambda x, k=k: x[k], stats))
            for e in np.flatnonzero(done[k]):
                found.episodes.append(Episode(k, t, float(rets[k, e]), int(lens[k, e]),
                                              float(eps[k]), means))
        self.episodes = self.episodes + done.sum(axis=1).astype(np.int32)
        self.state = self.state.replace(stats=self._reset_stats(
            self.state.stats, jnp.asarray(done.any(axis=1))))

    def evaluate(self, seed: int) -> np.ndarray:
        """[S, episodes] returns (raw scores; an unfinished episode counts what it scored)
        of greedy episodes on fresh envs; the training envs and buffers are untouched."""
        S, episodes = self.config.pairs, self.config.eval_episodes
        env = make_env(self.config, S * episodes, seed)
        try:
            obs = env.reset()
            ret = np.zeros(S * episodes)
            over = np.zeros(S * episodes, bool)
            key = jax.random.PRNGKey(seed)
            for _ in range(self.config.eval_max_steps):
                key, k = jax.random.split(key)
                actions = self._greedy(self.state.train.params, jax.random.split(k, S),
                                       jnp.asarray(split_seeds(obs, S)))
                ts = env.step(np.asarray(actions).reshape(-1))
                raw = ts.info.get("raw_reward", ts.reward)
                ret = np.where(over | ~ts.info["valid"], ret, ret + raw)
                over |= ts.info["episode_done"]
                obs = ts.obs
                if over.all():
                    break
            return ret.reshape(S, episodes)
        finally:
            env.close()

    def save_meta(self) -> dict[str, Any]:
        if not isinstance(self.env, SavableEnv):
            return {}
        return {"env_state": self.env.get_state(), "first": self.first.tolist(),
                "agent_episodes": self.episodes.tolist()}

    def restore(self, state: Any, meta: dict[str, Any]) -> None:
        self.state = shard_seeds(state, self.config.pairs)
        step = int(meta.get("step", 0))
        self.episodes = np.asarray(meta.get("agent_episodes", meta.get("episodes",
                                                                       self.episodes)), np.int32)
        if "env_state" in meta and isinstance(self.env, SavableEnv):
            try:  # games saved with the run: continue them exactly
                self.obs = self.env.set_state(meta["env_state"])
                self.first = np.asarray(meta["first"], bool)
                return
            except (ValueError, KeyError, TypeError) as err:
                print(f"warning: the saved env state cannot be read ({err}); the games "
                      "restart", file=sys.stderr)
        self.obs = self.env.reset(seed=self.config.seed + 7919 * step)
        self.first = np.ones_like(self.first)
        self.state = self._cut(self.state)  # the stored stream ends here

    def close(self) -> None:
        self.env.close()


def train_host(config: RunConfig, out: Path, resume: bool = False,
               stop_after_steps: int | None = None,
               from_step: int | None = None,
              verified_step: int | None = None) -> dict[str, Any]:
    """Run (or resume) an Atari / gymnasium run into `out`; returns results.json's content."""
    stepper = HostStepper(config)
    try:
        return drive(config, out, stepper, resume, stop_after_steps, from_step,
                     verified_step)
    finally:
        stepper.close()

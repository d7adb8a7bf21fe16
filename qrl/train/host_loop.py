"""The host-driven loop for environments that step outside JAX (Atari via ale-py, gymnasium
CartPole): the envs step in numpy, while acting, storing and learning are jitted functions
vmapped over seeds, each seed with its own key, buffer and networks."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qrl.agents import frame_buffer as fbuf
from qrl.agents import transition_buffer as tbuf
from qrl.agents.schedules import epsilon_from_config, epsilon_greedy
from qrl.agents.transition_buffer import Transition
from qrl.agents.update import TrainState, init_train_state, make_optimizer, make_update
from qrl.models.qnetwork import make_q_network
from qrl.train.bookkeeping import RunBook
from qrl.train.config import RunConfig
from qrl.train.control import Interrupted, stop_on_signals
from qrl.train.jax_loop import seed_keys
from qrl.train.memory import available_bytes, check_fits
from qrl.train.seed_axis import over_seeds, resolve_seed_axis
from qrl.train.sharding import shard_seeds


@struct.dataclass
class HostSeedState:
    """One seed's device state: networks, optimiser, replay buffer and key."""

    train: TrainState
    buffer: Any
    key: jax.Array


@dataclass
class HostEnv:
    """The vectorised environment for all seeds (S * E copies) and its shapes."""

    env: Any
    obs_shape: tuple[int, ...]
    n_actions: int
    pixels: bool


def make_env(config: RunConfig, copies: int, seed: int) -> HostEnv:
    """Atari games or gymnasium CartPole, `copies` of them."""
    if config.env.backend == "atari":
        from qrl.envs.atari import OBS_SHAPE, make_atari
        from qrl.envs.atari_python import AtariPyEnv

        kwargs = {}
        if config.env.max_episode_steps:
            kwargs["max_episode_frames"] = config.env.max_episode_steps * config.agent.frame_skip
        build = AtariPyEnv if config.env.atari_env == "python" else make_atari
        env = build(config.env.name, copies, seed=seed, sticky=config.env.sticky,
                    clip_reward=config.env.clip_reward, frame_skip=config.agent.frame_skip,
                    **kwargs)
        return HostEnv(env, tuple(OBS_SHAPE), env.n_actions, True)
    from qrl.envs.gymnasium_cartpole import N_ACTIONS, OBS_SHAPE, make_cartpole

    env = make_cartpole(copies, seed=seed, max_episode_steps=config.env.max_episode_steps or 500)
    return HostEnv(env, tuple(OBS_SHAPE), N_ACTIONS, False)


def check_memory(config: RunConfig, pixels: bool) -> None:
    """Refuse a replay buffer that cannot fit in this machine's memory."""
    if pixels:
        check_fits(config.agent.buffer_size, config.seeds, config.env.num_envs,
                   available_bytes())


class HostTrainer:
    """Jitted, seed-vmapped act / store / learn functions around a host environment."""

    def __init__(self, config: RunConfig, obs_shape: tuple[int, ...], n_actions: int,
                 pixels: bool) -> None:
        cfg, E = config.agent, config.env.num_envs
        self.config, self.pixels = config, pixels
        if not pixels and E != 1:
            raise ValueError("the gymnasium CartPole backend takes --envs 1 (use --env jax "
                             "for several envs per seed)")
        self.net = net = make_q_network(config.model, obs_shape, n_actions)
        optimizer = make_optimizer(cfg, cfg.train_freq * cfg.frame_skip)
        update = make_update(net.apply, optimizer, cfg)
        self.steps_per_update = max(1, cfg.train_freq // E)
        self.updates_per_call = max(1, E // cfg.train_freq)
        n_valid = net.n_actions
        choose = jax.vmap(epsilon_greedy, in_axes=(0, 0, None, None))
        example_obs = jnp.zeros((1, *obs_shape), jnp.uint8 if pixels else jnp.float32)

        def init(key):
            k_net, key = jax.random.split(key)
            params = net.init(k_net, example_obs)
            if pixels:
                buffer = fbuf.init(cfg.buffer_size, E, tuple(obs_shape[:2]), obs_shape[2])
            else:
                z = jnp.zeros(obs_shape, jnp.float32)
                buffer = tbuf.init(cfg.buffer_size, Transition(
                    z, jnp.zeros((), jnp.int32), jnp.zeros(()), z, jnp.zeros((), bool),
                    jnp.zeros((), bool)))
            return HostSeedState(init_train_state(params, optimizer), buffer, key)

        def act(params, key, obs, eps):
            """Next key and epsilon-greedy actions; takes only what it needs, so a call
            never copies the replay buffer."""
            key, k = jax.random.split(key)
            q = net.apply(params, obs)
            return key, choose(jax.random.split(k, E), q, eps, n_valid)

        def store(s, obs, action, reward, term, trunc, first, valid, next_obs):
            if pixels:
                buffer = fbuf.add(s.buffer, obs[..., -1], action, reward, term, trunc, first,
                                  valid)
            else:  # E == 1: an auto-reset step's transition is simply not stored
                added = tbuf.add(s.buffer, Transition(obs, action, reward, next_obs, term,
                                                      trunc))
                buffer = jax.tree.map(lambda new, old: jnp.where(valid[0], new, old),
                                      added, s.buffer)
            return s.replace(buffer=buffer)

        def learn(train, key, buffer):
            """`updates_per_call` updates on fresh samples, unrolled: inside a lax.scan
            (an XLA while loop) the classical network's convs ran 6x slower on the CPU."""
            sample = fbuf.sample if pixels else tbuf.sample
            steps = []
            for _ in range(self.updates_per_call):
                key, k = jax.random.split(key)
                train, metrics = update(train, sample(buffer, k, cfg.batch_size))
                steps.append(metrics)
            return train, key, jax.tree.map(lambda *m: jnp.stack(m), *steps)

        def close_stream(s):
            """After a resume the last stored step has no successor: mark it invalid."""
            if not pixels:
                return s
            b = s.buffer
            newest = (b.pos - 1) % b.valid.shape[1]
            return s.replace(buffer=b.replace(valid=b.valid.at[:, newest].set(False)))

        self.init = jax.jit(jax.vmap(init))
        self._act = jax.jit(jax.vmap(act))
        self.store = jax.jit(jax.vmap(store), donate_argnums=0)
        self.seed_axis = resolve_seed_axis(config.seed_axis, config.model.variant,
                                           config.model.qubits)
        self._learn = jax.jit(over_seeds(learn, self.seed_axis), donate_argnums=(0, 1))
        self.close_stream = jax.jit(jax.vmap(close_stream))

        def greedy(params, obs, key):
            keys = jax.random.split(key, obs.shape[0])
            return choose(keys, net.apply(params, obs), cfg.eval_epsilon, n_valid)

        self.greedy = jax.jit(jax.vmap(greedy))
        self.epsilon = jax.jit(jax.vmap(lambda t, ep: epsilon_from_config(cfg, t, ep),
                                        in_axes=(None, 0)))

    def act(self, state: HostSeedState, obs: jax.Array,
            eps: jax.Array) -> tuple[HostSeedState, jax.Array]:
        """Actions [S, E] for observations [S, E, ...]; the state's keys advance."""
        key, actions = self._act(state.train.params, state.key, obs, eps)
        return state.replace(key=key), actions

    def learn(self, state: HostSeedState) -> tuple[HostSeedState, dict[str, jax.Array]]:
        """Updates on samples of each seed's buffer; metrics [S, updates_per_call]."""
        train, key, metrics = self._learn(state.train, state.key, state.buffer)
        return state.replace(train=train, key=key), metrics


def split_seeds(x: np.ndarray, seeds: int) -> np.ndarray:
    return x.reshape(seeds, -1, *x.shape[1:])


def evaluate(trainer: HostTrainer, state: HostSeedState, config: RunConfig, seed: int,
             episodes: int) -> np.ndarray:
    """Returns [S, episodes] of greedy (epsilon 0.001) episodes on fresh environments."""
    S = config.seeds
    host = make_env(config, S * episodes, seed)
    try:
        obs = host.env.reset()
        ret = np.zeros(S * episodes)  # unclipped score so far; an unfinished episode counts
        over = np.zeros(S * episodes, bool)
        key = jax.random.PRNGKey(seed)
        for _ in range(config.eval_max_steps):
            key, k = jax.random.split(key)
            actions = trainer.greedy(state.train.params, jnp.asarray(split_seeds(obs, S)),
                                     jax.random.split(k, S))
            obs, reward, _, _, info = host.env.step(np.asarray(actions).reshape(-1))
            raw = info.get("raw_reward", reward)
            ret = np.where(over | ~info["valid"], ret, ret + raw)
            over |= info["episode_done"]
            if over.all():
                break
        return ret.reshape(S, episodes)
    finally:
        host.env.close()


def train_host(config: RunConfig, out: Path, resume: bool = False,
               stop_after_steps: int | None = None) -> dict[str, Any]:
    """Run (or resume) an Atari / gymnasium run into `out`; returns results.json's content."""
    S, E = config.seeds, config.env.num_envs
    host = make_env(config, S * E, config.seed)
    trainer = HostTrainer(config, host.obs_shape, host.n_actions, host.pixels)
    check_memory(config, host.pixels)
    cfg = config.agent
    frames_per_step = E * cfg.frame_skip
    total_steps = -(-config.total_frames // frames_per_step)
    state = trainer.init(seed_keys(config))
    meta: dict[str, Any] = {}
    if resume:
        from qrl.train.checkpoint import Checkpoints

        ckpt = Checkpoints(out / "checkpoints")
        if ckpt.latest() is not None:
            state, meta = ckpt.restore(state)
            if "env_state" not in meta:  # the games restart: the stored stream ends here
                state = trainer.close_stream(state)
        ckpt.close()
    state = shard_seeds(state, config.seeds)
    book = RunBook(config, out, meta if meta else None)
    step = int(meta.get("step", 0))
    save_every = config.chunk_steps * config.checkpoint_every_chunks
    eval_every = config.eval_every_frames
    next_eval = int(meta.get("next_eval", eval_every))
    losses, qs, lrs = meta.get("pending_metrics", [[[] for _ in range(S)] for _ in range(3)])
    try:
        if "env_state" in meta:  # games saved with the run: continue them exactly
            obs = host.env.set_state(meta["env_state"])
            first = np.asarray(meta["first"], bool)
        else:
            obs = host.env.reset(seed=config.seed + 7919 * step) if step else host.env.reset()
            first = np.ones(S * E, bool)
        with stop_on_signals() as stop:
            while step < total_steps:
                eps = trainer.epsilon(jnp.int32(step * E), jnp.asarray(book.episodes, jnp.int32))
                obs_dev = jnp.asarray(split_seeds(obs, S))
                state, actions = trainer.act(state, obs_dev, eps)
                actions = np.asarray(actions).reshape(-1)
                next_obs, reward, term, trunc, info = host.env.step(actions)
                state = trainer.store(
                    state, obs_dev, jnp.asarray(split_seeds(actions, S)),
                    *(jnp.asarray(split_seeds(x, S)) for x in (reward, term, trunc, first,
                                                             info["valid"], next_obs)))
                obs, first = next_obs, info["first"]
                step += 1
                frames = step * frames_per_step
                if step % trainer.steps_per_update == 0 and step * E >= cfg.learning_starts:
                    state, m = trainer.learn(state)
                    m = jax.device_get(m)
                    book.check_finite(m["loss"], np.ones_like(m["loss"], bool), frames,
                                      state.train.params)
                    for k in range(S):
                        losses[k].append(float(np.mean(m["loss"][k])))
                        qs[k].append(float(np.mean(m["q_mean"][k])))
                        lrs[k].append(float(np.mean(m["lr"][k])))
                done = split_seeds(info["episode_done"], S)
                if done.any():
                    rets = split_seeds(info["episode_return"], S)
                    lens = split_seeds(info["episode_length"], S)
                    eps_host = np.asarray(eps)
                    for k, e in zip(*np.nonzero(done), strict=True):
                        extra = {"td_loss": _mean(losses[k]), "mean_q": _mean(qs[k]),
                                 "lr": _mean(lrs[k]), "epsilon": float(eps_host[k]),
                                 "fps": round(book.fps, 1)}
                        book.episode(int(k), frames, float(rets[k, e]), int(lens[k, e]), extra)
                        losses[k], qs[k], lrs[k] = [], [], []
                if step % 100 == 0 or step == total_steps:
                    book.advance(frames)
                if eval_every and frames >= next_eval:
                    book.evaluation(frames, evaluate(trainer, state, config,
                                                     config.seed + 10**6 + step,
                                                     config.eval_episodes))
                    while next_eval <= frames:
                        next_eval += eval_every
                limit = stop_after_steps is not None and step >= stop_after_steps
                if (step % save_every == 0 or step == total_steps or stop or limit
                        or book.save_due()):
                    book.advance(frames)
                    extra = {"step": step, "next_eval": next_eval}
                    if hasattr(host.env, "get_state"):
                        extra |= {"env_state": host.env.get_state(), "first": first.tolist(),
                                  "pending_metrics": [losses, qs, lrs]}
                    book.save(step, state, extra)
                if stop:
                    raise Interrupted(f"stopped by signal {stop.signal} at frame {frames}")
                if limit:
                    raise Interrupted(f"stopped after {step} steps at frame {frames}")
        final = evaluate(trainer, state, config, config.seed + 2 * 10**6, config.eval_episodes)
        book.evaluation(book.frames, final)
        return book.finish(final)
    finally:
        host.env.close()
        book.close()


def _mean(values: list[float]) -> float | None:
    return float(np.mean(values)) if values else None

"""The fully jitted loop for JAX environments (gymnax CartPole, MinAtar): chunks of `lax.scan`,
vmapped over seeds, each seed with its own key, environments, buffer and networks."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qrl.agents import transition_buffer as tbuf
from qrl.agents.schedules import epsilon_from_config, epsilon_greedy
from qrl.agents.transition_buffer import Transition
from qrl.agents.update import TrainState, init_train_state, make_optimizer, make_update
from qrl.envs.jax_envs import JaxEnvState, make_jax_env
from qrl.models.qnetwork import QNetwork, make_q_network
from qrl.train.bookkeeping import RunBook
from qrl.train.config import RunConfig
from qrl.train.control import Interrupted, stop_on_signals
from qrl.train.sharding import shard_seeds


@struct.dataclass
class SeedState:
    """One seed's whole training state (the scan carry; checkpointed as is)."""

    train: TrainState
    buffer: tbuf.TransitionBufferState
    env_state: JaxEnvState
    obs: jax.Array
    key: jax.Array
    episodes: jax.Array


@dataclass(frozen=True, eq=False)
class JaxTrainer:
    """Pure pieces of a run: `init(key)`, `chunk(state, step)`, `evaluate(params, key)`."""

    config: RunConfig
    net: QNetwork
    steps_per_iter: int
    updates_per_iter: int
    iters_per_chunk: int
    init: Any
    chunk: Any
    evaluate: Any

    @property
    def chunk_steps(self) -> int:
        return self.steps_per_iter * self.iters_per_chunk

    def frames_at(self, steps: int) -> int:
        """Frames per seed after `steps` vector steps."""
        return steps * self.config.env.num_envs * self.config.agent.frame_skip


def make_jax_trainer(config: RunConfig) -> JaxTrainer:
    """Build the pure init / chunk / evaluate functions of one seed (vmap them over seeds)."""
    cfg, E = config.agent, config.env.num_envs
    env, env_params = make_jax_env(config.env.name, config.env.max_episode_steps)
    net = make_q_network(config.model, env.observation_shape, env.n_actions)
    steps_per_iter = max(1, cfg.train_freq // E)
    updates_per_iter = max(1, E // cfg.train_freq)
    iters = max(1, config.chunk_steps // steps_per_iter)
    optimizer = make_optimizer(cfg, cfg.train_freq * cfg.frame_skip)
    update = make_update(net.apply, optimizer, cfg)
    n_valid = net.n_actions
    obs_shape = env.observation_shape
    env_step = jax.vmap(env.step, in_axes=(0, 0, 0, None))
    env_reset = jax.vmap(env.reset, in_axes=(0, None))
    choose = jax.vmap(epsilon_greedy, in_axes=(0, 0, None, None))

    def init(key: jax.Array) -> SeedState:
        k_net, k_env, key = jax.random.split(key, 3)
        params = net.init(k_net, jnp.zeros((1, *obs_shape), jnp.float32))
        obs, env_state = env_reset(jax.random.split(k_env, E), env_params)
        example = Transition(jnp.zeros(obs_shape, jnp.float32), jnp.zeros((), jnp.int32),
                             jnp.zeros(()), jnp.zeros(obs_shape, jnp.float32),
                             jnp.zeros((), bool), jnp.zeros((), bool))
        buffer = tbuf.init(cfg.buffer_size, example)
        return SeedState(init_train_state(params, optimizer), buffer, env_state, obs, key,
                         jnp.zeros((), jnp.int32))

    def act_and_store(s: SeedState, t: jax.Array):
        key, k_act, k_env = jax.random.split(s.key, 3)
        eps = epsilon_from_config(cfg, t * E, s.episodes)
        q = net.apply(s.train.params, s.obs)
        actions = choose(jax.random.split(k_act, E), q, eps, n_valid)
        next_obs, obs, env_state, reward, term, trunc, info = env_step(
            jax.random.split(k_env, E), s.env_state, actions, env_params)
        buffer = tbuf.add(s.buffer, Transition(s.obs, actions, reward, next_obs, term, trunc))
        done = info["done"]
        s = s.replace(buffer=buffer, env_state=env_state, obs=obs, key=key,
                      episodes=s.episodes + done.sum().astype(jnp.int32))
        out = {"done": done, "return": info["episode_return"],
               "length": info["episode_length"], "epsilon": eps}
        return s, out

    def learn(s: SeedState) -> tuple[SeedState, dict]:
        key, k = jax.random.split(s.key)
        batch = tbuf.sample(s.buffer, k, cfg.batch_size)
        train, metrics = update(s.train, batch)
        return s.replace(train=train, key=key), {**metrics, "updated": jnp.ones((), bool)}

    def skip(s: SeedState) -> tuple[SeedState, dict]:
        shape = jax.eval_shape(learn, s)[1]
        return s, {k: jnp.zeros(v.shape, v.dtype) for k, v in shape.items()}

    def iteration(s: SeedState, t0: jax.Array):
        s, outs = jax.lax.scan(act_and_store, s, t0 + jnp.arange(steps_per_iter))
        ready = (t0 + steps_per_iter) * E >= cfg.learning_starts  # unbatched: a real cond

        def learn_all(s):
            return jax.lax.scan(lambda c, _: learn(c), s, None, length=updates_per_iter)

        def skip_all(s):
            return jax.lax.scan(lambda c, _: skip(c), s, None, length=updates_per_iter)

        s, metrics = jax.lax.cond(ready, learn_all, skip_all, s)
        return s, (outs, metrics)

    def chunk(s: SeedState, step: jax.Array):
        starts = step + steps_per_iter * jnp.arange(iters)
        return jax.lax.scan(iteration, s, starts)

    max_steps = min(config.eval_max_steps,
                    int(getattr(env_params, "max_steps_in_episode", config.eval_max_steps)))
    n_eval = config.eval_episodes

    def evaluate(params: Any, key: jax.Array) -> jax.Array:
        k_reset, key = jax.random.split(key)
        obs, state = env_reset(jax.random.split(k_reset, n_eval), env_params)

        def step(c, _):
            obs, state, key, ret, over = c
            key, k_act, k_env = jax.random.split(key, 3)
            q = net.apply(params, obs)
            a = choose(jax.random.split(k_act, n_eval), q, cfg.eval_epsilon, n_valid)
            _, obs, state, reward, _, _, info = env_step(
                jax.random.split(k_env, n_eval), state, a, env_params)
            ret = ret + jnp.where(over, 0.0, reward)
            return (obs, state, key, ret, over | info["done"]), None

        init_c = (obs, state, key, jnp.zeros(n_eval), jnp.zeros(n_eval, bool))
        (_, _, _, ret, _), _ = jax.lax.scan(step, init_c, None, length=max_steps)
        return ret

    return JaxTrainer(config, net, steps_per_iter, updates_per_iter, iters, init, chunk, evaluate)


def seed_keys(config: RunConfig) -> jax.Array:
    """One independent key per seed."""
    base = jax.random.PRNGKey(config.seed)
    return jax.vmap(lambda k: jax.random.fold_in(base, k))(jnp.arange(config.seeds))


def train_jax(config: RunConfig, out: Path, resume: bool = False,
              stop_after_chunks: int | None = None) -> dict[str, Any]:
    """Run (or resume) a JAX-env training run into `out`; returns results.json's content."""
    trainer = make_jax_trainer(config)
    init = jax.jit(jax.vmap(trainer.init))
    chunk = jax.jit(jax.vmap(trainer.chunk, in_axes=(0, None)))
    evaluate = jax.jit(jax.vmap(trainer.evaluate))
    eval_base = jax.random.fold_in(jax.random.PRNGKey(config.seed), 10**6)
    total_steps = -(-config.total_frames // trainer.frames_at(1))
    n_chunks = -(-total_steps // trainer.chunk_steps)
    keys = seed_keys(config)
    state = init(keys)
    meta: dict[str, Any] = {}
    if resume:
        from qrl.train.checkpoint import Checkpoints

        ckpt = Checkpoints(out / "checkpoints")
        if ckpt.latest() is not None:
            state, meta = ckpt.restore(state)
        ckpt.close()
    state = shard_seeds(state, config.seeds)
    book = RunBook(config, out, meta if meta else None)
    start_chunk = int(meta.get("chunk", 0))
    eval_every = config.eval_every_frames
    next_eval = int(meta.get("next_eval", eval_every))
    try:
        with stop_on_signals() as stop:
            for c in range(start_chunk, n_chunks):
                step0 = c * trainer.chunk_steps
                new_state, (outs, metrics) = chunk(state, jnp.int32(step0))
                outs, metrics = jax.device_get((outs, metrics))
                frames_end = trainer.frames_at(step0 + trainer.chunk_steps)
                book.check_finite(metrics["loss"], metrics["updated"], frames_end,
                                 new_state.train.params)
                state = new_state
                _log_chunk(book, trainer, step0, outs, metrics)
                book.advance(frames_end)
                if eval_every and frames_end >= next_eval:
                    returns = np.asarray(evaluate(state.train.params,
                                                  jax.random.split(jax.random.fold_in(
                                                      eval_base, c), config.seeds)))
                    book.evaluation(frames_end, returns)
                    next_eval += eval_every * max(1, -(-(frames_end - next_eval + 1)
                                                      // eval_every))
                done_chunks = c + 1
                last = done_chunks == n_chunks
                if done_chunks % config.checkpoint_every_chunks == 0 or last or stop or (
                        stop_after_chunks is not None and done_chunks >= stop_after_chunks
                ) or book.save_due():
                    book.save(done_chunks, state, {"chunk": done_chunks, "next_eval": next_eval})
                if stop:
                    raise Interrupted(f"stopped by signal {stop.signal} at frame {frames_end}")
                if stop_after_chunks is not None and done_chunks >= stop_after_chunks:
                    raise Interrupted(f"stopped after {done_chunks} chunks at frame {frames_end}")
        final = np.asarray(evaluate(state.train.params,
                                    jax.random.split(jax.random.fold_in(eval_base, 2**31 - 1),
                                                     config.seeds)))
        book.evaluation(book.frames, final)
        return book.finish(final)
    finally:
        book.close()


def _log_chunk(book: RunBook, trainer: JaxTrainer, step0: int, outs: dict,
               metrics: dict) -> None:
    """Log each finished episode of a chunk with the chunk's learning statistics."""
    E = trainer.config.env.num_envs
    done = outs["done"].reshape(trainer.config.seeds, -1, E)  # [S, steps, E]
    rets = outs["return"].reshape(done.shape)
    lens = outs["length"].reshape(done.shape)
    eps = outs["epsilon"].reshape(trainer.config.seeds, -1)
    upd = metrics["updated"].reshape(trainer.config.seeds, -1)
    for k in range(trainer.config.seeds):
        mask = upd[k]
        stats = {name: (float(np.mean(metrics[name].reshape(trainer.config.seeds, -1)[k][mask]))
                        if mask.any() else None)
                 for name in ("loss", "q_mean", "lr")}
        extra = {"td_loss": stats["loss"], "mean_q": stats["q_mean"], "lr": stats["lr"],
                 "fps": round(book.fps, 1)}
        for t, e in zip(*np.nonzero(done[k]), strict=True):
            book.episode(k, trainer.frames_at(step0 + int(t) + 1), float(rets[k, t, e]),
                         int(lens[k, t, e]), {**extra, "epsilon": float(eps[k, t])})

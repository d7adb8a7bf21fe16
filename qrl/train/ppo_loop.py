"""PPO on the JAX environments as a run driver's `Stepper` (qrl/train/driver.py): chunks of
vector steps, vmapped over seeds, each seed with its own key, envs, learner and a rollout
buffer that fills one vector step at a time; when it is full (every num_steps vector steps)
the PPO round runs. The step counter is shared by all seeds, so that `lax.cond` stays a
branch under vmap (no seed pays for an update it does not run). Same keys, same order:
the steps of `make_train` (agents/ppo/train.py), so a chunked run is the whole-loop run.

    stepper = PPOStepper(PPOConfig(), "CartPole-v1", ModelConfig(variant="mlp"), seeds=4)
    advance = stepper.advance(0, 1000)  # vector steps 1..1000: finished episodes
    returns = stepper.evaluate(seed=1)  # [seeds, eval_episodes], the argmax policy

A run (`RunConfig.algo == "ppo"`, `--algo ppo`) is `train_ppo`: this stepper under the
run driver (qrl/train/driver.py), with DQN's run folders, records, checkpoints and resume.
Records carry the latest round's METRICS and lr (None before the seed's first round).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from qrl.agents.ppo.config import PPOConfig
from qrl.agents.ppo.rollout import Rollout
from qrl.agents.ppo.train import RunnerState, as_rollout, make_env_step, make_learn, make_train
from qrl.agents.ppo.update import METRICS
from qrl.models.qnetwork import ModelConfig
from qrl.train.bookkeeping import diverged_seeds
from qrl.train.config import RunConfig
from qrl.train.driver import Advance, Episode, drive
from qrl.train.hyper_axis import pair_hypers, pair_seeds


@struct.dataclass
class PPOSeedState:
    """One seed's whole training state (the scan carry; checkpointed as is)."""

    runner: RunnerState
    rollout: Rollout           # [T, E] the round being collected
    last: dict[str, jax.Array]  # the latest round's metrics (METRICS + lr)
    rounds_since: jax.Array    # int32 rounds since the seed's last finished episode


class PPOStepper:
    """`advance` and `evaluate` of a PPO run on a gymnax env (see `driver.Stepper`).
    `seed_index[k]`: the seed whose key, envs and evaluations vmapped learner k has (a
    learning-rate grid's pairs, hyper_axis.py); default k."""

    loss_key, loss_name = "value_loss", "value loss"  # the driver's health check

    def __init__(self, config: PPOConfig, env_name: str = "CartPole-v1",
                 model: ModelConfig | None = None, seeds: int = 1, seed: int = 0,
                 chunk_steps: int = 1000, eval_episodes: int = 10,
                 eval_max_steps: int = 27_000, critic_variant: str | None = None,
                 inverse_temperature: bool = False, max_episode_steps: int | None = None,
                 lrs: np.ndarray | None = None, seed_index: np.ndarray | None = None) -> None:
        self.config, self.seeds, self.chunk_steps = config, seeds, chunk_steps
        self.seed_index = np.arange(seeds) if seed_index is None else np.asarray(seed_index)
        pairs = len(self.seed_index)
        train = make_train(config, env_name, model, critic_variant, inverse_temperature,
                           max_episode_steps)
        self.actor_critic = ac = train.actor_critic
        env, env_params = train.env
        T = config.num_steps
        env_step, learn = make_env_step(ac, env, env_params, config), make_learn(ac, config)

        def init(key: jax.Array, lr: jax.Array) -> PPOSeedState:
            runner = train.init(key, lr)
            _, first = jax.eval_shape(env_step, runner)
            empty = jax.tree.map(lambda x: jnp.zeros((T, *x.shape), x.dtype), as_rollout(first))
            zero = jnp.zeros((), jnp.float32)
            return PPOSeedState(runner, empty, {k: zero for k in (*METRICS, "lr")},
                                jnp.zeros((), jnp.int32))

        def one_step(s: PPOSeedState, t: jax.Array) -> tuple[PPOSeedState, dict]:
            """Vector step t + 1 (t shared by the seeds): act, store, learn when full."""
            runner, out = env_step(s.runner)
            rollout = jax.tree.map(lambda buf, x: buf.at[t % T].set(x), s.rollout,
                                   as_rollout(out))
            full = (t + 1) % T == 0
            runner, last = jax.lax.cond(full, learn, lambda r, _: (r, s.last), runner, rollout)
            since = s.rounds_since + full.astype(jnp.int32)
            ended = out.done.any()
            step_out = {"done": out.done, "return": out.episode_return,
                        "length": out.episode_length, "last": last, "rounds": since,
                        "learned": runner.learner.rounds > 0}
            return PPOSeedState(runner, rollout, last, jnp.where(ended, 0, since)), step_out

        def chunk(s: PPOSeedState, step: jax.Array, n: jax.Array):
            """`n` <= chunk_steps vector steps from `step` (the rest of the scan idles)."""
            idle = jax.tree.map(lambda x: jnp.zeros(x.shape, x.dtype),
                                jax.eval_shape(one_step, s, step)[1])

            def body(c, i):
                return jax.lax.cond(i < n, one_step, lambda c, _: (c, idle), c, step + i)

            return jax.lax.scan(body, s, jnp.arange(chunk_steps))

        max_steps = min(eval_max_steps, int(getattr(env_params, "max_steps_in_episode",
                                                    eval_max_steps)))
        step_envs = jax.vmap(env.step, in_axes=(0, 0, 0, None))

        def evaluate(params: Any, key: jax.Array) -> jax.Array:
            k_reset, key = jax.random.split(key)
            obs, state = jax.vmap(env.reset, in_axes=(0, None))(
                jax.random.split(k_reset, eval_episodes), env_params)

            def step(c, _):
                obs, state, key, ret, over = c
                key, k_env = jax.random.split(key)
                action = jnp.argmax(ac.logits(params, obs), -1).astype(jnp.int32)
                ts = step_envs(jax.random.split(k_env, eval_episodes), state, action,
                               env_params)
                ret = ret + jnp.where(over, 0.0, ts.reward)
                return (ts.obs, ts.state, key, ret, over | ts.done), None

            c = (obs, state, key, jnp.zeros(eval_episodes), jnp.zeros(eval_episodes, bool))
            return jax.lax.scan(step, c, None, length=max_steps)[0][3]

        base = jax.random.PRNGKey(seed)
        keys = jax.vmap(lambda k: jax.random.fold_in(base, k))(jnp.asarray(self.seed_index))
        lrs = np.full(pairs, config.lr, np.float32) if lrs is None else np.asarray(lrs,
                                                                                  np.float32)
        self._chunk = jax.jit(jax.vmap(chunk, in_axes=(0, None, None)))
        self._evaluate = jax.jit(jax.vmap(evaluate))
        self.state = jax.jit(jax.vmap(init))(keys, jnp.asarray(lrs))

    def advance(self, step: int, n: int) -> Advance:
        """Vector steps step+1 .. step+n: the episodes that finished, in order."""
        state, outs = self._chunk(self.state, jnp.int32(step), jnp.int32(n))
        outs = jax.device_get(outs)
        self.state = state
        bad = diverged_seeds(outs["last"]["value_loss"][:, :n], state.runner.learner.params)
        return Advance(_episodes(outs, step, n), bad)

    def evaluate(self, seed: int) -> np.ndarray:
        keys = jax.random.split(jax.random.PRNGKey(seed), self.seeds)[self.seed_index]
        return np.asarray(self._evaluate(self.state.runner.learner.params, keys))

    def save_meta(self) -> dict[str, Any]:
        return {}

    def restore(self, state: Any, meta: dict[str, Any]) -> None:
        self.state = state


def _episodes(outs: dict, step: int, n: int) -> list[Episode]:
    """The finished episodes of a chunk's outputs ([S, chunk_steps, ...]), seed by seed; each
    carries the latest round's metrics (None before the seed's first round) and `updates`,
    the rounds since the seed's previous finished episode (epsilon: None, PPO has none)."""
    done = outs["done"][:, :n]
    found = []
    for k in range(done.shape[0]):
        for t, e in zip(*np.nonzero(done[k]), strict=True):
            learned = bool(outs["learned"][k, t])
            stats = {m: float(v[k, t]) if learned else None for m, v in outs["last"].items()}
            stats["updates"] = int(outs["rounds"][k, t])
            found.append(Episode(k, step + int(t) + 1, float(outs["return"][k, t, e]),
                                 int(outs["length"][k, t, e]), None, stats))
    return found


def ppo_stepper(config: RunConfig) -> PPOStepper:
    """The PPOStepper of a PPO run's config (its pairs: seeds, or a learning-rate grid's)."""
    agent = config.agent
    return PPOStepper(agent, config.env.name, config.model, seeds=config.seeds,
                      seed=config.seed, chunk_steps=config.chunk_steps,
                      eval_episodes=config.eval_episodes, eval_max_steps=config.eval_max_steps,
                      critic_variant=agent.critic,
                      inverse_temperature=agent.inverse_temperature,
                      max_episode_steps=config.env.max_episode_steps,
                      lrs=np.asarray(pair_hypers(config)[0]), seed_index=pair_seeds(config))


def train_ppo(config: RunConfig, out: Path, resume: bool = False,
              stop_after_steps: int | None = None, stop_after_chunks: int | None = None,
              from_step: int | None = None, verified_step: int | None = None) -> dict[str, Any]:
    """Run (or resume) a PPO run into `out` (as `jax_loop.train_jax`); results.json's content."""
    if stop_after_chunks is not None:
        stop_after_steps = stop_after_chunks * config.chunk_steps
    return drive(config, out, ppo_stepper(config), resume, stop_after_steps, from_step,
                 verified_step)

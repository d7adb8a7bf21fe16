"""The whole PPO run as one jitted function (PureJaxRL's `make_train(config) -> train(rng)`)
on the JAX environments (gymnax CartPole-v1, the MinAtar games: qrl/envs/jax_envs.py).

    train = make_train(PPOConfig(), "CartPole-v1", ModelConfig(variant="mlp"))
    out = jax.jit(jax.vmap(train))(jax.random.split(jax.random.PRNGKey(0), 4))  # 4 seeds
    out["metrics"]["episode_return"]  # [seeds, num_updates]

`train(rng, lr=None)`: `lr` (a scalar, traced) replaces config.lr, so
`jax.vmap(train)(keys, lrs)` runs a learning-rate axis in the same program.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from qrl.agents.ppo.config import PPOConfig
from qrl.agents.ppo.policy import ActorCritic, make_actor_critic
from qrl.agents.ppo.rollout import Rollout
from qrl.agents.ppo.rules import log_prob
from qrl.agents.ppo.update import PPOState, init_state, make_update
from qrl.envs.jax_envs import JaxEnv, JaxEnvState, make_jax_env
from qrl.models.qnetwork import ModelConfig


@struct.dataclass
class RunnerState:
    """One seed's whole training state between rounds."""

    learner: PPOState
    env_state: JaxEnvState
    obs: jax.Array  # [E, *obs_shape]
    key: jax.Array


@struct.dataclass
class Collected:
    """A round's rollout and what its env steps reported ([T, E] leaves)."""

    rollout: Rollout
    episode_return: jax.Array  # of episodes finished at that step (0 elsewhere)
    finished: jax.Array        # bool: an episode finished at that step


def make_collect(ac: ActorCritic, env: JaxEnv, env_params: Any,
                 config: PPOConfig) -> Callable[[RunnerState], tuple[RunnerState, Collected]]:
    """`collect(state) -> (state, Collected)`: num_steps vector steps of the current policy."""
    E = config.num_envs
    env_step = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def one_step(s: RunnerState, _: Any) -> tuple[RunnerState, tuple]:
        key, k_act, k_env = jax.random.split(s.key, 3)
        params = s.learner.params
        logits, value = ac.apply(params, s.obs)
        action = jax.random.categorical(k_act, logits).astype(jnp.int32)
        ts = env_step(jax.random.split(k_env, E), s.env_state, action, env_params)
        reward = ts.reward
        if config.bootstrap_truncated:  # the step limit is not the task's end
            cut = ts.truncated & ~ts.terminated
            reward = reward + config.gamma * jnp.where(cut, ac.value(params, ts.next_obs), 0.0)
        step = (s.obs, action, jax.vmap(log_prob)(logits, action), value, reward, ts.done,
                ts.episode_return, ts.done)
        return RunnerState(s.learner, ts.state, ts.obs, key), step

    def collect(s: RunnerState) -> tuple[RunnerState, Collected]:
        s, (obs, a, lp, v, r, d, ret, fin) = jax.lax.scan(one_step, s, None, config.num_steps)
        return s, Collected(Rollout(obs, a, lp, v, r, d), ret, fin)

    return collect


def make_train(config: PPOConfig, env_name: str = "CartPole-v1",
               model: ModelConfig | None = None, critic_variant: str | None = None,
               inverse_temperature: bool = False,
               max_episode_steps: int | None = None) -> Callable[..., dict[str, Any]]:
    """`train(rng, lr=None) -> {"state": RunnerState, "metrics": {name: [num_updates]}}`:
    the PPO run of `model`'s actor and critic (policy.py) on `env_name`, for one seed.
    Metrics per round: update.METRICS, lr, episode_return (the mean return of the episodes
    that finished during the round's rollout; NaN if none) and episodes (their number)."""
    model = ModelConfig(variant="mlp") if model is None else model
    env, env_params = make_jax_env(env_name, max_episode_steps)
    ac = make_actor_critic(model, env.observation_shape, env.n_actions, critic_variant,
                           inverse_temperature)
    collect = make_collect(ac, env, env_params, config)
    update = make_update(ac, config)
    E = config.num_envs

    def init(rng: jax.Array, lr: jax.Array | float | None = None) -> RunnerState:
        k_net, k_env, key = jax.random.split(rng, 3)
        params = ac.init(k_net, jnp.zeros((1, *env.observation_shape), jnp.float32))
        obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_env, E),
                                                                env_params)
        return RunnerState(init_state(params, config, lr), env_state, obs, key)

    def round_(s: RunnerState, _: Any) -> tuple[RunnerState, dict[str, jax.Array]]:
        s, got = collect(s)
        key, k_update = jax.random.split(s.key)
        last_value = ac.value(s.learner.params, s.obs)
        learner, metrics = update(s.learner, got.rollout, last_value, k_update)
        n = got.finished.sum()
        mean = got.episode_return.sum() / jnp.maximum(n, 1)
        metrics |= {"episodes": n, "episode_return": jnp.where(n > 0, mean, jnp.nan)}
        return RunnerState(learner, s.env_state, s.obs, key), metrics

    def train(rng: jax.Array, lr: jax.Array | float | None = None) -> dict[str, Any]:
        state, metrics = jax.lax.scan(round_, init(rng, lr), None, config.num_updates)
        return {"state": state, "metrics": metrics}

    train.actor_critic = ac  # type: ignore[attr-defined]
    train.init = init  # type: ignore[attr-defined]
    train.round = round_  # type: ignore[attr-defined]
    return train

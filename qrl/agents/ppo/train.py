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


@struct.dataclass
class StepOut:
    """One vector step of the current policy ([E] leaves)."""

    obs: jax.Array
    action: jax.Array
    log_prob: jax.Array
    value: jax.Array
    reward: jax.Array          # with gamma V(last obs) added at truncations (config)
    done: jax.Array
    episode_return: jax.Array  # of the episode finished at that step (0 elsewhere)
    episode_length: jax.Array


def make_env_step(ac: ActorCritic, env: JaxEnv, env_params: Any,
                  config: PPOConfig) -> Callable[[RunnerState], tuple[RunnerState, StepOut]]:
    """`env_step(state) -> (state, StepOut)`: sample the policy's actions, step the E envs."""
    E = config.num_envs
    step_envs = jax.vmap(env.step, in_axes=(0, 0, 0, None))

    def env_step(s: RunnerState) -> tuple[RunnerState, StepOut]:
        key, k_act, k_env = jax.random.split(s.key, 3)
        params = s.learner.params
        logits, value = ac.apply(params, s.obs)
        action = jax.random.categorical(k_act, logits).astype(jnp.int32)
        ts = step_envs(jax.random.split(k_env, E), s.env_state, action, env_params)
        reward = ts.reward
        if config.bootstrap_truncated:  # the step limit is not the task's end
            cut = ts.truncated & ~ts.terminated
            reward = reward + config.gamma * jnp.where(cut, ac.value(params, ts.next_obs), 0.0)
        out = StepOut(s.obs, action, jax.vmap(log_prob)(logits, action), value, reward,
                      ts.done, ts.episode_return, ts.episode_length)
        return RunnerState(s.learner, ts.state, ts.obs, key), out

    return env_step


def as_rollout(out: StepOut) -> Rollout:
    """The rollout-buffer fields of (stacked) step outputs."""
    return Rollout(out.obs, out.action, out.log_prob, out.value, out.reward, out.done)


def make_collect(ac: ActorCritic, env: JaxEnv, env_params: Any,
                 config: PPOConfig) -> Callable[[RunnerState], tuple[RunnerState, Collected]]:
    """`collect(state) -> (state, Collected)`: num_steps vector steps of the current policy."""
    env_step = make_env_step(ac, env, env_params, config)

    def collect(s: RunnerState) -> tuple[RunnerState, Collected]:
        s, out = jax.lax.scan(lambda c, _: env_step(c), s, None, config.num_steps)
        return s, Collected(as_rollout(out), out.episode_return, out.done)

    return collect


def make_learn(ac: ActorCritic, config: PPOConfig) -> Callable[
        [RunnerState, Rollout], tuple[RunnerState, dict[str, jax.Array]]]:
    """`learn(state, rollout) -> (state, metrics)`: one PPO round on a full rollout, the
    bootstrap value read at the state's observation."""
    update = make_update(ac, config)

    def learn(s: RunnerState, rollout: Rollout) -> tuple[RunnerState, dict[str, jax.Array]]:
        key, k_update = jax.random.split(s.key)
        last_value = ac.value(s.learner.params, s.obs)
        learner, metrics = update(s.learner, rollout, last_value, k_update)
        return RunnerState(learner, s.env_state, s.obs, key), metrics

    return learn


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
    learn = make_learn(ac, config)
    E = config.num_envs

    def init(rng: jax.Array, lr: jax.Array | float | None = None) -> RunnerState:
        k_net, k_env, key = jax.random.split(rng, 3)
        params = ac.init(k_net, jnp.zeros((1, *env.observation_shape), jnp.float32))
        obs, env_state = jax.vmap(env.reset, in_axes=(0, None))(jax.random.split(k_env, E),
                                                                env_params)
        return RunnerState(init_state(params, config, lr), env_state, obs, key)

    def round_(s: RunnerState, _: Any) -> tuple[RunnerState, dict[str, jax.Array]]:
        s, got = collect(s)
        s, metrics = learn(s, got.rollout)
        n = got.finished.sum()
        mean = got.episode_return.sum() / jnp.maximum(n, 1)
        metrics |= {"episodes": n, "episode_return": jnp.where(n > 0, mean, jnp.nan)}
        return s, metrics

    def train(rng: jax.Array, lr: jax.Array | float | None = None) -> dict[str, Any]:
        state, metrics = jax.lax.scan(round_, init(rng, lr), None, config.num_updates)
        return {"state": state, "metrics": metrics}

    train.env = (env, env_params)  # type: ignore[attr-defined]
    train.actor_critic = ac  # type: ignore[attr-defined]
    train.init = init  # type: ignore[attr-defined]
    train.round = round_  # type: ignore[attr-defined]
    return train

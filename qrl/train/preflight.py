"""Everything a run can refuse before it writes anything: the env's sizes, the network built
for them, and the agent's state (replay buffers included) against this machine's memory."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from qrl.errors import ConfigError
from qrl.train.config import RunConfig
from qrl.train.memory import FIT_FRACTION, available_bytes


def env_spec(config: RunConfig) -> tuple[tuple[int, ...], int, Any]:
    """(observation shape, action count, observation dtype) of the run's env, without
    starting it."""
    import jax.numpy as jnp

    backend = config.env.backend
    if backend == "atari":
        from qrl.envs.atari import OBS_SHAPE, n_actions

        return OBS_SHAPE, n_actions(config.env.name), jnp.uint8
    if backend == "gymnasium":
        from qrl.envs.gymnasium_cartpole import N_ACTIONS, OBS_SHAPE

        return OBS_SHAPE, N_ACTIONS, jnp.float32
    from qrl.envs.jax_envs import n_actions, observation_shape

    return observation_shape(config.env.name), n_actions(config.env.name), jnp.float32


def state_bytes(config: RunConfig, shape: tuple[int, ...], actions: int, dtype: Any) -> int:
    """Bytes of one seed's agent state (parameters, optimizer, replay buffer), traced only:
    builds the network (a network that does not fit the env raises here)."""
    import jax

    from qrl.agents.dqn import make_agent
    from qrl.models.qnetwork import make_q_network

    try:
        net = make_q_network(config.model, shape, actions)
        agent = make_agent(config.agent, net, shape, config.env.num_envs, dtype)
    except ConfigError:
        raise
    except ValueError as err:  # the builders' refusals of sizes that do not fit
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(f"{config.variant} on {config.env.name}: {first}") from None
    leaves = jax.tree.leaves(jax.eval_shape(agent.init, jax.random.PRNGKey(0)))
    return sum(math.prod(x.shape) * x.dtype.itemsize for x in leaves)


def ppo_state_bytes(config: RunConfig, shape: tuple[int, ...], actions: int) -> int:
    """Bytes of one PPO learner's state (actor, critic, Adam's moments, the rollout buffer),
    traced only: builds the actor and critic (one that does not fit the env raises here)."""
    import jax
    import jax.numpy as jnp

    from qrl.agents.ppo.policy import make_actor_critic

    try:
        ac = make_actor_critic(config.model, shape, actions, config.agent.critic,
                               config.agent.inverse_temperature)
    except ConfigError:
        raise
    except ValueError as err:
        first = str(err).splitlines()[0] if str(err) else type(err).__name__
        raise ConfigError(f"{config.variant} on {config.env.name}: {first}") from None
    params = jax.eval_shape(ac.init, jax.random.PRNGKey(0), jnp.zeros((1, *shape)))
    size = sum(math.prod(x.shape) * x.dtype.itemsize for x in jax.tree.leaves(params))
    rollout = config.agent.batch_size * (math.prod(shape) + 5) * 4
    return 3 * size + rollout


def check_memory(need: int, avail: int | None, what: str) -> None:
    """Refuse a state of `need` bytes above FIT_FRACTION of the `avail` bytes free."""
    if avail is not None and need > FIT_FRACTION * avail:
        raise ConfigError(f"{what} need {need / 2**30:.1f} GiB but {avail / 2**30:.1f} GiB is "
                          "free; pass a smaller --buffer-size/--buffer or fewer --seeds")


def preflight(config: RunConfig) -> None:
    """Check `config` and build what the run will build, refusing with one ConfigError line;
    nothing is written."""
    config.check()
    shape, actions, dtype = env_spec(config)
    if config.algo == "ppo":
        check_memory(config.pairs * ppo_state_bytes(config, shape, actions), available_bytes(),
                     f"the PPO learners' states ({config.pairs} seeds)")
        return
    # first a floor of the replay alone (one frame per stored step), before the network is
    # built: an absurd --buffer-size is refused before any engine compiles
    frame = math.prod(shape[:-1] if config.env.backend == "atari" else shape)
    floor = config.agent.buffer_size * frame * np.dtype(dtype).itemsize
    check_memory(config.pairs * floor, available_bytes(),
                 f"the replay buffers alone ({config.pairs} seeds, "
                 f"{config.agent.buffer_size:,} per seed)")
    need = config.pairs * state_bytes(config, shape, actions, dtype)
    check_memory(need, available_bytes(),
                 f"the agents' states ({config.pairs} seeds, replay "
                 f"{config.agent.buffer_size:,} per seed)")

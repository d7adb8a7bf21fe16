"""Actor and critic built from qrl's Q-network factory (docs/model.md section 10).

The actor is the model's network with one output per action, read as logits: for `pqc`
logits_a = o_a <Z_a> (CleanQRL's form), for the hybrids their readouts (or Dense head), for
`mlp`/`mlp-small`/`minatar`/`minatar-small` the classical network's last Dense. Jerbi et al.'s
softmax-PQC adds a trainable inverse temperature beta (init 1): logits = beta x that.
The critic is the same model with a single output, V(s) (for `pqc`: V = o_v <Z_0>, a second
circuit of the same shape), or, with `critic_variant`, another (e.g. classical) network.
pi(a|s) = softmax(logits). Parameters: {"actor": ..., "critic": ..., ["beta"]}.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace
from typing import Any

import jax
import jax.numpy as jnp

from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig, QNetwork, make_q_network


@dataclass(frozen=True, eq=False)
class ActorCritic:
    """`init(key, obs)` -> params; `apply(params, obs[..., *obs_shape])` -> (logits[..., A],
    value[...])."""

    actor: QNetwork
    critic: QNetwork
    n_actions: int
    inverse_temperature: bool = False

    def init(self, key: jax.Array, example_obs: jax.Array) -> dict[str, Any]:
        k_actor, k_critic = jax.random.split(key)
        params = {"actor": self.actor.init(k_actor, example_obs),
                  "critic": self.critic.init(k_critic, example_obs)}
        if self.inverse_temperature:
            params["beta"] = jnp.ones((), jnp.float32)
        return params

    def logits(self, params: dict[str, Any], obs: jax.Array) -> jax.Array:
        logits = self.actor.apply(params["actor"], obs)
        return logits * params["beta"] if self.inverse_temperature else logits

    def value(self, params: dict[str, Any], obs: jax.Array) -> jax.Array:
        return self.critic.apply(params["critic"], obs)[..., 0]

    def apply(self, params: dict[str, Any], obs: jax.Array) -> tuple[jax.Array, jax.Array]:
        return self.logits(params, obs), self.value(params, obs)


def make_actor_critic(model: ModelConfig, obs_shape: Sequence[int], n_actions: int,
                      critic_variant: str | None = None,
                      inverse_temperature: bool = False) -> ActorCritic:
    """The actor and critic of `model` for an observation shape and action count;
    `critic_variant` (a classical network name such as "mlp") replaces the critic's model."""
    if model.shots:
        raise ConfigError("--shots is not supported by PPO yet (its actor and critic read "
                          "exact expectations); drop --shots")
    actor = make_q_network(model, obs_shape, n_actions)
    if actor.n_actions != n_actions:
        raise ConfigError(f"the actor of {model.variant} reads {actor.n_actions} of the "
                          f"{n_actions} actions; PPO needs a logit per action (a Dense-output "
                          "variant reads them all)")
    critic_model = model if critic_variant is None else replace(
        ModelConfig(), variant=critic_variant, conv=model.conv)
    critic = make_q_network(critic_model, obs_shape, 1)
    return ActorCritic(actor, critic, n_actions, inverse_temperature)

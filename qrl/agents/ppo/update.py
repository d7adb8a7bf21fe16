"""PPO's pure update: the loss of one minibatch, and `update_epochs` shuffled passes of
`num_minibatches` Adam steps over a rollout (grad-norm clip first, as PureJaxRL)."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from qrl.agents.layer_groups import BASE_GROUPS, SCALE_GROUPS, layer_groups
from qrl.agents.ppo.config import PPOConfig
from qrl.agents.ppo.policy import ActorCritic
from qrl.agents.ppo.rollout import Batch, Rollout, flat_batch, minibatches
from qrl.agents.ppo.rules import (
    approx_kl,
    clip_fraction,
    clipped_policy_loss,
    clipped_value_loss,
    entropy,
    log_prob,
    normalize,
)

METRICS = ("policy_loss", "value_loss", "entropy", "approx_kl", "clip_frac")
"""What each update records (means over its epochs x minibatches), besides its lr."""


@struct.dataclass
class PPOState:
    """One seed's learner: parameters, optimizer state, rounds done and its base lr."""

    params: Any
    opt_state: optax.OptState
    rounds: jax.Array  # int32 rollout + update rounds done
    lr: jax.Array      # the base learning rate (a state value: an lr axis can be vmapped)


def group_labels(params: dict[str, Any], split: tuple[str, ...]) -> dict[str, Any]:
    """Each leaf's layer group (layer_groups.py) in the actor and the critic; beta's:
    "circuit"."""
    return {k: "circuit" if k == "beta" else layer_groups(v, split) for k, v in params.items()}


def make_optimizer(config: PPOConfig) -> optax.GradientTransformation:
    """Global-norm clip, then Adam's direction (the rate is applied by `make_update`),
    scaled per layer group by rate / lr where config.group_lrs names a group."""
    parts = [optax.scale_by_adam(eps=config.adam_eps)]
    if config.max_grad_norm is not None:
        parts.insert(0, optax.clip_by_global_norm(config.max_grad_norm))
    if config.group_lrs:
        rates = dict(config.group_lrs)
        split = tuple(g for g in SCALE_GROUPS if g in rates)
        factors = {g: rates.get(g, config.lr) / config.lr for g in BASE_GROUPS + split}
        parts.append(optax.multi_transform({g: optax.scale(f) for g, f in factors.items()},
                                           functools.partial(group_labels, split=split)))
    return optax.chain(*parts)


def init_state(params: Any, config: PPOConfig, lr: jax.Array | float | None = None) -> PPOState:
    lr = config.lr if lr is None else lr
    return PPOState(params, make_optimizer(config).init(params), jnp.zeros((), jnp.int32),
                    jnp.asarray(lr, jnp.float32))


def lr_at(config: PPOConfig, base_lr: jax.Array, rounds: jax.Array) -> jax.Array:
    """The rate of round `rounds` (0-based): base x (1 - rounds / num_updates) when
    annealed (PureJaxRL's schedule: constant within a round), else base."""
    if not config.anneal_lr:
        return base_lr
    return base_lr * (1.0 - rounds.astype(jnp.float32) / config.num_updates)


def ppo_loss(params: Any, ac: ActorCritic, batch: Batch,
             config: PPOConfig) -> tuple[jax.Array, dict[str, jax.Array]]:
    """(policy loss + vf_coef value loss - ent_coef entropy, METRICS) of one minibatch."""
    logits, values = ac.apply(params, batch.obs)
    log_probs = jax.vmap(log_prob)(logits, batch.action)
    adv = normalize(batch.advantage) if config.normalize_advantages else batch.advantage
    policy_loss = clipped_policy_loss(log_probs, batch.log_prob, adv, config.clip_eps)
    value_loss = clipped_value_loss(values, batch.value, batch.target, config.clip_value)
    ent = jax.vmap(entropy)(logits).mean()
    total = policy_loss + config.vf_coef * value_loss - config.ent_coef * ent
    old = jax.lax.stop_gradient(log_probs)
    return total, {"policy_loss": policy_loss, "value_loss": value_loss, "entropy": ent,
                   "approx_kl": approx_kl(old, batch.log_prob),
                   "clip_frac": clip_fraction(old, batch.log_prob, config.clip_eps)}


def make_update(ac: ActorCritic, config: PPOConfig) -> Callable[
        [PPOState, Rollout, jax.Array, jax.Array], tuple[PPOState, dict[str, jax.Array]]]:
    """`update(state, rollout, last_value[E], key) -> (state, metrics)`: one PPO round on a
    rollout (unbatched: one seed)."""
    optimizer = make_optimizer(config)
    grad_fn = jax.grad(ppo_loss, has_aux=True)

    def update(state: PPOState, rollout: Rollout, last_value: jax.Array,
               key: jax.Array) -> tuple[PPOState, dict[str, jax.Array]]:
        batch = flat_batch(rollout, last_value, config.gamma, config.gae_lambda)
        lr = lr_at(config, state.lr, state.rounds)

        def step(c: tuple, mb: Batch) -> tuple[tuple, dict]:
            params, opt_state = c
            grads, metrics = grad_fn(params, ac, mb, config)
            direction, opt_state = optimizer.update(grads, opt_state, params)
            params = jax.tree.map(lambda p, d: p - lr * d, params, direction)
            return (params, opt_state), metrics

        def epoch(c: tuple, k: jax.Array) -> tuple[tuple, dict]:
            return jax.lax.scan(step, c, minibatches(batch, k, config.num_minibatches))

        keys = jax.random.split(key, config.update_epochs)
        (params, opt_state), metrics = jax.lax.scan(epoch, (state.params, state.opt_state),
                                                    keys)
        metrics = {k: v.mean() for k, v in metrics.items()} | {"lr": lr}
        return PPOState(params, opt_state, state.rounds + 1, state.lr), metrics

    return update

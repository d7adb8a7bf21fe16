"""PPO's rules, one pure unbatched function each (rlax style; vmap or mean them yourself).

Schulman et al. 2017, "Proximal Policy Optimization Algorithms" (arXiv 1707.06347), with
generalized advantage estimation (Schulman et al. 2016, arXiv 1506.02438) and the value clip
and KL estimate of CleanRL / PureJaxRL.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp


def gae(rewards: jax.Array, values: jax.Array, dones: jax.Array, last_value: jax.Array,
        gamma: float, lam: float) -> jax.Array:
    """Generalized advantage estimates A[T] of one env's rollout.

    rewards[T], values[T] = V(s_t), dones[T] (1 where the episode ended with step t: no
    bootstrap from s_{t+1} and the trace stops), last_value = V(s_T) (the observation after
    the rollout). delta_t = r_t + gamma (1 - d_t) V(s_{t+1}) - V(s_t),
    A_t = delta_t + gamma lam (1 - d_t) A_{t+1}. The value targets are A + values.
    """
    not_done = 1.0 - dones.astype(values.dtype)
    next_values = jnp.concatenate([values[1:], jnp.reshape(last_value, (1,))])
    deltas = rewards + gamma * not_done * next_values - values

    def back(a_next: jax.Array, x: tuple[jax.Array, jax.Array]) -> tuple[jax.Array, jax.Array]:
        delta, nd = x
        a = delta + gamma * lam * nd * a_next
        return a, a

    _, adv = jax.lax.scan(back, jnp.zeros_like(last_value), (deltas, not_done), reverse=True)
    return adv


def normalize(x: jax.Array, eps: float = 1e-8) -> jax.Array:
    """(x - mean) / (std + eps) over all of x (PPO's per-minibatch advantage normalisation)."""
    return (x - x.mean()) / (x.std() + eps)


def clipped_policy_loss(log_probs: jax.Array, old_log_probs: jax.Array,
                        advantages: jax.Array, clip_eps: float) -> jax.Array:
    """PPO's clipped surrogate, negated for descent: -mean(min(r A, clip(r, 1-eps, 1+eps) A)).

    log_probs[B] = log pi_new(a|s) (differentiated), old_log_probs[B] = log pi_old(a|s) (from
    the rollout, constant), advantages[B]; r = exp(log_probs - old_log_probs). Returns a scalar.
    """
    ratio = jnp.exp(log_probs - old_log_probs)
    clipped = jnp.clip(ratio, 1.0 - clip_eps, 1.0 + clip_eps)
    return -jnp.minimum(ratio * advantages, clipped * advantages).mean()


def clipped_value_loss(values: jax.Array, old_values: jax.Array, targets: jax.Array,
                       clip_eps: float | None) -> jax.Array:
    """0.5 mean(max((V - G)^2, (V_old + clip(V - V_old, -eps, eps) - G)^2)) (CleanRL/PureJaxRL);
    clip_eps None: the plain 0.5 mean((V - G)^2). values[B], old_values[B], targets[B]."""
    loss = jnp.square(values - targets)
    if clip_eps is not None:
        clipped = old_values + jnp.clip(values - old_values, -clip_eps, clip_eps)
        loss = jnp.maximum(loss, jnp.square(clipped - targets))
    return 0.5 * loss.mean()


def log_prob(logits: jax.Array, action: jax.Array) -> jax.Array:
    """log softmax(logits)[action]: logits[A], action an int scalar."""
    return jax.nn.log_softmax(logits)[action]


def entropy(logits: jax.Array) -> jax.Array:
    """The entropy -sum_a p_a log p_a of softmax(logits[A]) (a scalar)."""
    logp = jax.nn.log_softmax(logits)
    return -(jnp.exp(logp) * logp).sum()


def approx_kl(log_probs: jax.Array, old_log_probs: jax.Array) -> jax.Array:
    """KL(pi_old || pi_new) estimated as mean((r - 1) - log r) (Schulman's k3; CleanRL)."""
    log_ratio = log_probs - old_log_probs
    return (jnp.expm1(log_ratio) - log_ratio).mean()


def clip_fraction(log_probs: jax.Array, old_log_probs: jax.Array, clip_eps: float) -> jax.Array:
    """The fraction of samples whose ratio lies outside [1 - eps, 1 + eps]."""
    ratio = jnp.exp(log_probs - old_log_probs)
    return (jnp.abs(ratio - 1.0) > clip_eps).mean()

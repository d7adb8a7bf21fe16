"""Double DQN training state, optimizer and one pure, jit- and vmap-able gradient update."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import jax
import jax.numpy as jnp
import optax
from flax import struct

from qrl.agents.config import DDQNConfig
from qrl.agents.layer_groups import group_rates, scale_by_group
from qrl.agents.targets import double_q_target, dqn_target, td_loss
from qrl.agents.transition_buffer import Transition

QApply = Callable[[Any, jax.Array], jax.Array]


@struct.dataclass
class TrainState:
    """Online and target parameters, optimizer state and the number of updates done."""

    params: Any
    target_params: Any
    opt_state: optax.OptState
    step: jax.Array  # int32 updates done


def make_lr_schedule(config: DDQNConfig, frames_per_update: int | None = None) -> optax.Schedule:
    """Learning rate per update: linear learning_rate -> lr_end over lr_decay_frames, or
    constant."""
    if config.lr_schedule == "constant":
        return optax.constant_schedule(config.learning_rate)
    fpu = config.frames_per_update() if frames_per_update is None else int(frames_per_update)
    if fpu <= 0:
        raise ValueError(f"frames_per_update={frames_per_update}; it must be a positive int")
    updates = max(1, round(config.lr_decay_frames / fpu))
    return optax.linear_schedule(config.learning_rate, config.lr_end, updates)


def make_optimizer(
    config: DDQNConfig, frames_per_update: int | None = None, traced: bool = False,
    pair: tuple[Any, Any] | None = None,
) -> optax.GradientTransformation:
    """Adam (or centered RMSProp) on the config's lr schedule (frames_per_update defaults to
    train_freq * frame_skip).

    `lr_<group>` fields set a rate per layer group (qrl/agents/layer_groups.py). The current
    (base) learning rate is kept in `opt_state.hyperparams["learning_rate"]`. `traced`
    (a hyper-parameter grid, qrl/train/hyper_axis.py): the state also holds "reward_scale",
    and a constant learning rate is a state value, so each pair of the axis has its own:
    `pair` (learning rate, reward scale; traced values under vmap) is the one this state
    starts from (left out: the config's; a decaying rate keeps its schedule).
    """

    rates = group_rates(config)

    def build(learning_rate: float) -> optax.GradientTransformation:
        eps = {} if config.optimizer_eps is None else {"eps": config.optimizer_eps}
        if config.optimizer == "rmsprop":
            opt = optax.rmsprop(learning_rate, decay=0.95, centered=True, **eps)
        else:
            opt = optax.adam(learning_rate, **eps)
        if rates:  # a rate per group: each group's step scaled by its rate / learning_rate
            opt = optax.chain(opt, scale_by_group(rates, config.learning_rate))
        if config.max_grad_norm is None:
            return opt
        return optax.chain(optax.clip_by_global_norm(config.max_grad_norm), opt)

    schedule = make_lr_schedule(config, frames_per_update)
    if traced:  # (inject_hyperparams makes every argument of `build` a state value)
        def build_traced(learning_rate: float,
                         reward_scale: float) -> optax.GradientTransformation:
            del reward_scale  # only carried in the state, read by `make_update`
            return build(learning_rate)

        rate, scale = pair if pair is not None else (config.learning_rate, config.reward_scale)
        lr = rate if config.lr_schedule == "constant" else schedule
        return optax.inject_hyperparams(build_traced)(learning_rate=lr, reward_scale=scale)
    return optax.inject_hyperparams(build)(learning_rate=schedule)


def init_train_state(params: Any, optimizer: optax.GradientTransformation) -> TrainState:
    """A fresh state: target = online parameters, step 0."""
    return TrainState(
        params=params,
        target_params=jax.tree_util.tree_map(jnp.array, params),
        opt_state=optimizer.init(params),
        step=jnp.zeros((), jnp.int32),
    )


def _current_lr(opt_state: optax.OptState) -> jax.Array:
    """The learning rate used by the last update (NaN if the optimizer does not expose it)."""
    hyper = getattr(opt_state, "hyperparams", None)
    if hyper is None or "learning_rate" not in hyper:
        return jnp.asarray(jnp.nan, jnp.float32)
    return jnp.asarray(hyper["learning_rate"], jnp.float32)


def _global_norm(tree: Any) -> jax.Array:
    """Euclidean norm of all leaves of a pytree together."""
    leaves = jax.tree_util.tree_leaves(tree)
    return jnp.sqrt(sum(jnp.sum(jnp.square(x)) for x in leaves))


def _update_target(config: DDQNConfig, params: Any, target: Any, step: jax.Array) -> Any:
    """Target network after update number `step` (1-based): hard, soft, or soft plus hard."""
    if config.target_update in ("soft", "soft+hard"):
        target = optax.incremental_update(params, target, config.tau)
    if config.target_update in ("hard", "soft+hard"):
        copy = step % config.target_period == 0
        target = jax.tree_util.tree_map(lambda p, t: jnp.where(copy, p, t), params, target)
    return target


def make_update(
    q_apply: QApply, optimizer: optax.GradientTransformation, config: DDQNConfig
) -> Callable[[TrainState, Transition], tuple[TrainState, dict[str, jax.Array]]]:
    """A pure `update(state, batch) -> (state, metrics)`; q_apply(params, obs[B, ...]) -> q[B, A].

    metrics: "loss" (mean TD loss), "q_mean" (mean Q(s, a) of the batch), "target_mean",
    "lr" (this update's learning rate) and "grad_norm" (global norm before any clipping).
    """
    batched_loss = jax.vmap(lambda q, a, y: td_loss(q, a, y, config.loss))
    double = jax.vmap(lambda on, tg, r, d: double_q_target(on, tg, r, d, config.gamma))
    plain = jax.vmap(lambda tg, r, d: dqn_target(tg, r, d, config.gamma))

    def forward(params: Any, obs: jax.Array, key: jax.Array | None) -> jax.Array:
        """q_apply, given a key only with shots (each forward its own N-shot draw)."""
        return q_apply(params, obs) if key is None else q_apply(params, obs, key)

    def td_targets(params: Any, target_params: Any, batch: Transition, keys=(None,) * 3,
                   scale: jax.Array | None = None):
        """Bootstrapped targets, computed outside the gradient (plain forwards only), on
        rewards times `scale` (a traced reward scale) or config.reward_scale."""
        reward = batch.reward
        if scale is not None:
            reward = reward * scale
        elif config.reward_scale != 1.0:
            reward = reward * config.reward_scale
        q_next_target = forward(target_params, batch.next_obs, keys[1])
        if config.target == "double":
            q_next_online = forward(params, batch.next_obs, keys[2])
            return double(q_next_online, q_next_target, reward, batch.terminated)
        return plain(q_next_target, reward, batch.terminated)

    def loss_fn(params: Any, targets: jax.Array, batch: Transition, key=None):
        q = forward(params, batch.obs, key)
        action = jnp.asarray(batch.action, jnp.int32)
        loss = jnp.mean(batched_loss(q, action, targets))
        q_taken = jnp.take_along_axis(q, action[:, None], axis=-1)[:, 0]
        return loss, (jnp.mean(q_taken), jnp.mean(targets))

    def update(state: TrainState, batch: Transition,
               key: jax.Array | None = None) -> tuple[TrainState, dict[str, jax.Array]]:
        """`key` only for networks with shots (fresh draws for each forward and gradient)."""
        keys = (None,) * 3 if key is None else tuple(jax.random.split(key, 3))
        hyper = getattr(state.opt_state, "hyperparams", {})
        targets = jax.lax.stop_gradient(td_targets(state.params, state.target_params, batch,
                                                   keys, hyper.get("reward_scale")))
        grad_fn = jax.value_and_grad(loss_fn, has_aux=True)
        (loss, (q_mean, target_mean)), grads = grad_fn(state.params, targets, batch, keys[0])
        updates, opt_state = optimizer.update(grads, state.opt_state, state.params)
        params = optax.apply_updates(state.params, updates)
        step = state.step + 1
        target_params = _update_target(config, params, state.target_params, step)
        metrics = {
            "loss": loss,
            "q_mean": q_mean,
            "target_mean": target_mean,
            "lr": _current_lr(opt_state),
            "grad_norm": _global_norm(grads),
        }
        new_state = TrainState(params, target_params, opt_state, step.astype(jnp.int32))
        return new_state, metrics

    return update

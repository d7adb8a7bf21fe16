"""The PPO stepper (qrl/train/ppo_loop.py): its chunks are the whole-loop run's steps, and a
checkpoint in the middle of a round resumes exactly."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from qrl.agents.ppo import PPOConfig, make_train
from qrl.models.qnetwork import ModelConfig
from qrl.train.checkpoint import Checkpoints
from qrl.train.ppo_loop import PPOStepper

CONFIG = PPOConfig(num_envs=2, num_steps=8, num_minibatches=2, update_epochs=2,
                   total_timesteps=48)  # 3 rounds = 24 vector steps
MODEL = ModelConfig(variant="mlp-small")


def params_of(runner):
    return [np.asarray(x) for x in jax.tree.leaves(runner.learner.params)]


def test_checkpoint_mid_round_resumes_exactly(tmp_path):
    """Steps 1..10 (a round and a part-filled rollout), checkpoint, 11..24; then the
    checkpoint restored and 11..24 again: the same parameters, bit for bit, and the same
    episodes. Planted: the rollout buffer left out of the state (restored empty)."""
    stepper = PPOStepper(CONFIG, "CartPole-v1", MODEL, seeds=2, chunk_steps=16)
    stepper.advance(0, 10)
    ckpt = Checkpoints(tmp_path / "checkpoints")
    ckpt.save(10, stepper.state, {"step": 10})
    first = stepper.advance(10, 14)
    want = params_of(stepper.state.runner)
    state, meta = ckpt.restore(stepper.state, 10)
    ckpt.close()
    stepper.restore(state, meta)
    again = stepper.advance(10, 14)
    for a, b in zip(params_of(stepper.state.runner), want, strict=True):
        np.testing.assert_array_equal(a, b)
    assert first.episodes == again.episodes and len(first.episodes) > 0
    assert int(stepper.state.runner.learner.rounds[0]) == 3


@pytest.mark.slow
def test_chunks_are_the_whole_loop_run():
    """Chunks of 10 and 14 vector steps give make_train's parameters (keys fold_in(seed,
    k)); evaluation returns one row per seed."""
    stepper = PPOStepper(CONFIG, "CartPole-v1", MODEL, seeds=2, chunk_steps=16,
                         eval_episodes=3, eval_max_steps=50)
    stepper.advance(0, 10)
    stepper.advance(10, 14)
    keys = jax.vmap(lambda k: jax.random.fold_in(jax.random.PRNGKey(0), k))(jnp.arange(2))
    whole = jax.jit(jax.vmap(make_train(CONFIG, "CartPole-v1", MODEL)))(keys)
    for a, b in zip(params_of(stepper.state.runner), params_of(whole["state"]), strict=True):
        np.testing.assert_allclose(a, b, rtol=1e-5, atol=1e-6)
    returns = stepper.evaluate(seed=1)
    assert returns.shape == (2, 3) and np.all((returns >= 1) & (returns <= 50))

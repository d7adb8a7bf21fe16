"""The Atari host loop's replay buffer holds exactly the env's own transitions.

The frame buffer stores each frame once and rebuilds stacks at sampling; this checks the
whole path (host loop -> agent.observe -> frame buffer -> sample) against what the ale-py
env itself returned: every sampled (obs, action, reward, next_obs, terminated, truncated)
is a step the env made, frames from before its game's start read as zeros (as the env's own
first observation has them), and only the env's real transitions can be drawn.
"""

import jax
import numpy as np
import pytest

from qrl.agents import frame_buffer as fbuf
from qrl.agents.config import DDQNConfig
from qrl.models.qnetwork import ModelConfig
from qrl.train.config import EnvConfig, RunConfig
from qrl.train.host_loop import HostStepper

E, STEPS, DRAWS = 2, 450, 2000


def recorded_run():
    cfg = RunConfig(env=EnvConfig("breakout", "atari", num_envs=E),
                    model=ModelConfig(variant="classical-small"),
                    agent=DDQNConfig(buffer_size=4000, batch_size=8, learning_starts=10**9),
                    seeds=1, total_frames=STEPS * E * 4, chunk_steps=50, eval_every_frames=0,
                    tensorboard=False, checkpoint_minutes=0.0)
    stepper = HostStepper(cfg)
    steps, env_step = [], stepper.env.step

    def step(actions):
        before = stepper.obs.copy()
        ts = env_step(actions)
        steps.append(dict(obs=before, action=np.asarray(actions).copy(), next_obs=ts.obs.copy(),
                          reward=ts.reward.copy(), terminated=ts.terminated.copy(),
                          truncated=ts.truncated.copy(), valid=ts.info["valid"].copy(),
                          first=ts.info["first"].copy()))
        return ts

    stepper.env.step = step
    try:
        stepper.advance(0, STEPS)
        return steps, jax.tree.map(lambda x: x[0], stepper.state.buffer)
    finally:
        stepper.close()


@pytest.mark.slow
def test_sampled_transitions_are_the_envs_own():
    steps, buf = recorded_run()
    assert sum(s["terminated"].sum() for s in steps) >= 2  # games ended inside the run
    first_obs = steps[0]["obs"]
    assert not first_obs[..., :3].any() and first_obs[..., 3].any()  # the env pads with zeros
    real = [(t, e) for t, s in enumerate(steps) for e in range(E) if s["valid"][e]]
    assert int(fbuf.num_valid(buf)) == len(real) - E  # all but each stream's newest step
    start, since = np.zeros((len(steps), E), int), np.zeros(E, int)
    fresh = np.ones(E, bool)
    for t, s in enumerate(steps):  # the step at which the game of (t, e) began
        since = np.where(fresh, t, since)
        start[t], fresh = since, s["first"]
    by_frames = {}
    for t, e in real:
        s = steps[t]
        key = (s["obs"][e, ..., -1].tobytes(), s["next_obs"][e, ..., -1].tobytes())
        by_frames.setdefault(key, []).append((t, e))
    drawn = jax.tree.map(np.asarray, fbuf.sample(buf, jax.random.PRNGKey(1), DRAWS))

    def same(k, t, e):
        s = steps[t]
        n_obs, n_next = min(4, t - start[t, e] + 1), min(4, t - start[t, e] + 2)
        return (np.array_equal(drawn.obs[k, ..., 4 - n_obs:], s["obs"][e, ..., 4 - n_obs:])
                and not drawn.obs[k, ..., :4 - n_obs].any()
                and np.array_equal(drawn.next_obs[k, ..., 4 - n_next:],
                                   s["next_obs"][e, ..., 4 - n_next:])
                and not drawn.next_obs[k, ..., :4 - n_next].any()
                and drawn.action[k] == s["action"][e] and drawn.reward[k] == s["reward"][e]
                and drawn.terminated[k] == s["terminated"][e]
                and drawn.truncated[k] == s["truncated"][e])

    for k in range(DRAWS):
        key = (drawn.obs[k, ..., -1].tobytes(), drawn.next_obs[k, ..., -1].tobytes())
        assert any(same(k, t, e) for t, e in by_frames.get(key, [])), f"draw {k}"
    assert drawn.terminated.any()  # terminal transitions are among the draws

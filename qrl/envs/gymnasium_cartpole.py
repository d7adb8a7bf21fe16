"""gymnasium's CartPole-v1 on the host, E copies, a `SavableEnv` (qrl.envs.common).

`reset() -> obs[E, 4]` float32; `step(actions[E]) -> (obs, reward, terminated, truncated,
info)` numpy arrays with gymnasium 1.x next-step autoreset: the step after an episode ends
ignores its action and returns the reset observation (`info["first"]`, `~info["valid"]`).
`info` also holds `episode_done`, `episode_return`, `episode_length` of finished episodes.
Truncation is the 500-step limit (`max_episode_steps` changes it).
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from qrl.envs.common import (
    ClosingEnv,
    EpisodeTracker,
    HostStep,
    check_actions,
    env_seeds,
    json_to_rng,
    rng_to_json,
)

OBS_SHAPE: tuple[int] = (4,)
N_ACTIONS: int = 2


class CartPoleVecEnv(ClosingEnv):
    """E gymnasium CartPole-v1 envs behind gymnasium's SyncVectorEnv (next-step autoreset)."""

    def __init__(self, num_envs: int, seed: int = 0, max_episode_steps: int = 500) -> None:
        """Build the vector env; call `reset()` before the first `step`."""
        if not isinstance(num_envs, int | np.integer) or num_envs < 1:
            raise ValueError(f"num_envs must be a positive integer, got {num_envs!r}")
        if max_episode_steps < 1:
            raise ValueError(f"max_episode_steps must be >= 1, got {max_episode_steps}")
        self.num_envs = int(num_envs)
        self.seed = int(seed)
        self.n_actions = N_ACTIONS
        self.observation_shape = OBS_SHAPE
        self._env = gym.vector.SyncVectorEnv(
            [
                lambda: gym.make("CartPole-v1", max_episode_steps=int(max_episode_steps))
                for _ in range(self.num_envs)
            ],
            autoreset_mode=gym.vector.AutoresetMode.NEXT_STEP,
        )
        self._tracker = EpisodeTracker(self.num_envs)
        self._was_reset = False

    def reset(self, seed: int | None = None) -> np.ndarray:
        """Start new episodes in every env (seeded from `seed`, else the constructor's seed)."""
        if seed is None and self._was_reset:
            obs, _ = self._env.reset()
        else:
            seeds = env_seeds(self.seed if seed is None else seed, self.num_envs)
            obs, _ = self._env.reset(seed=[int(s) for s in seeds])
        self._tracker.reset()
        self._was_reset = True
        return np.asarray(obs, np.float32)

    def step(self, actions: Any) -> HostStep:
        """Act in every env; returns (obs, reward, terminated, truncated, info) arrays."""
        if not self._was_reset:
            raise ValueError("call reset() before step()")
        a = check_actions(actions, self.num_envs, self.n_actions)
        obs, reward, terminated, truncated, _ = self._env.step(a.astype(np.int64))
        reward = np.asarray(reward, np.float32)
        terminated = np.asarray(terminated, bool)
        truncated = np.asarray(truncated, bool)
        first = self._tracker.pending_reset.copy()
        info = self._tracker.update(reward, terminated | truncated, first)
        return HostStep(np.asarray(obs, np.float32), reward, terminated, truncated, info)

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue these episodes exactly, as a JSON-able dict."""
        if not self._was_reset:
            raise ValueError("call reset() before get_state()")
        envs = []
        for env in self._env.envs:
            cart = env.unwrapped
            envs.append({"state": np.asarray(cart.state, np.float64).tolist(),
                         "beyond": cart.steps_beyond_terminated,
                         "elapsed": env.get_wrapper_attr("_elapsed_steps"),
                         "rng": rng_to_json(cart.np_random.bit_generator.state)})
        return {"envs": envs, "autoreset": np.asarray(self._env._autoreset_envs).tolist(),
                "tracker": self._tracker.state()}

    def set_state(self, state: dict[str, Any]) -> np.ndarray:
        """Restore `get_state()`'s dict; returns the current observations."""
        if len(state.get("envs", ())) != self.num_envs:
            raise ValueError(f"the saved env state holds {len(state.get('envs', ()))} envs, "
                             f"this run has {self.num_envs}; resume with the same --seeds/--envs")
        rngs = [json_to_rng(saved["rng"]) for saved in state["envs"]]  # nothing unpickled
        self.reset()  # the vector env's and wrappers' own bookkeeping, then overwritten
        for k, (env, saved) in enumerate(zip(self._env.envs, state["envs"], strict=True)):
            cart = env.unwrapped
            cart.state = np.asarray(saved["state"], np.float64)
            cart.steps_beyond_terminated = saved["beyond"]
            env.set_wrapper_attr("_elapsed_steps", saved["elapsed"])
            cart.np_random.bit_generator.state = rngs[k]
            self._env._env_obs[k] = np.asarray(cart.state, np.float32)
        self._env._autoreset_envs = np.asarray(state["autoreset"], bool)
        self._tracker.restore(state["tracker"])
        return np.stack([np.asarray(e.unwrapped.state, np.float32) for e in self._env.envs])

    def close(self) -> None:
        """Close the envs."""
        self._env.close()


def make_cartpole(num_envs: int, seed: int = 0, max_episode_steps: int = 500) -> CartPoleVecEnv:
    """E host-side CartPole-v1 envs with the Atari wrapper's step signature."""
    return CartPoleVecEnv(num_envs, seed=seed, max_episode_steps=max_episode_steps)

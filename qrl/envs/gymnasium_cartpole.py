"""gymnasium's CartPole-v1 on the host, E copies, with the same interface as `AtariVecEnv`.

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

from qrl.envs.atari import ClosingEnv, EpisodeTracker, check_actions, env_seeds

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

    def step(
        self, actions: Any
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, np.ndarray]]:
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
        return np.asarray(obs, np.float32), reward, terminated, truncated, info

    def close(self) -> None:
        """Close the envs."""
        self._env.close()


def make_cartpole(num_envs: int, seed: int = 0, max_episode_steps: int = 500) -> CartPoleVecEnv:
    """E host-side CartPole-v1 envs with the Atari wrapper's step signature."""
    return CartPoleVecEnv(num_envs, seed=seed, max_episode_steps=max_episode_steps)

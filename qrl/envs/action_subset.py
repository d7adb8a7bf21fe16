"""A subset of a host env's actions: the agent picks index j, the env executes actions[j].

Freinberger et al.'s Pong runs (docs/model.md §8) use {NOOP, RIGHT, LEFT}: in ale-py's minimal Pong
set ['NOOP', 'FIRE', 'RIGHT', 'LEFT', 'RIGHTFIRE', 'LEFTFIRE'] the indices 0, 2, 3.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qrl.envs.common import HostStep

ACTION_SETS = {"reduced": ("NOOP", "RIGHT", "LEFT")}


def action_indices(game: str, names: tuple[str, ...]) -> tuple[int, ...]:
    """Indices of the named actions in `game`'s minimal action set (ConfigError if absent)."""
    from ale_py import Action, ALEInterface, LoggerMode

    from qrl.envs.atari import _rom_path, check_game
    from qrl.errors import ConfigError

    ALEInterface.setLoggerMode(LoggerMode.Error)
    ale = ALEInterface()
    ale.loadROM(str(_rom_path(check_game(game))))
    minimal = list(ale.getMinimalActionSet())
    missing = [n for n in names if getattr(Action, n) not in minimal]
    if missing:
        raise ConfigError(f"{game} has no action {', '.join(missing)}; --actions reduced is "
                          f"for games with {', '.join(names)} (Pong)")
    return tuple(minimal.index(getattr(Action, n)) for n in names)


class ActionSubset:
    """`env` with n_actions = len(actions); step(j) executes actions[j] (any HostEnv)."""

    def __init__(self, env: Any, actions: tuple[int, ...]) -> None:
        self.env = env
        self.actions = np.asarray(actions, np.int64)
        self.n_actions = len(actions)
        self.num_envs = env.num_envs
        self.observation_shape = env.observation_shape

    def __getattr__(self, name: str) -> Any:  # get_state, set_state, ... of the env
        return getattr(self.env, name)

    def reset(self, seed: int | None = None) -> np.ndarray:
        return self.env.reset(seed=seed)

    def step(self, actions: Any) -> HostStep:
        a = np.asarray(actions, np.int64)
        if a.size and (a.min() < 0 or a.max() >= self.n_actions):
            raise ValueError(f"actions must be in 0..{self.n_actions - 1}, got {a}")
        ts = self.env.step(self.actions[a])
        if "action" in ts.info:  # what was executed, as the agent's index
            executed = np.asarray(ts.info["action"])
            lookup = {int(v): j for j, v in enumerate(self.actions)}
            ts.info["action"] = np.asarray([lookup.get(int(v), -1) for v in executed],
                                           executed.dtype)
        return ts

    def close(self) -> None:
        self.env.close()

"""Atari games through ale-py's native vector env with the DeepMind preprocessing.

`make_atari` wraps `ale_py.AtariVectorEnv`, which does in C++ what the DeepMind DQN papers
do: up to 30 no-op starts, frame skip 4 with a max over the last two frames, 84x84 grey,
a stack of the last 4 frames, FIRE on reset where the game has it, the minimal action set,
and a limit of 108,000 frames (27,000 agent steps) per game. Sticky actions
(`repeat_action_probability`, Machado et al. 2018 use 0.25) are an option, off by default.

Observations come back channels last, `[E, 84, 84, 4]` uint8, the newest frame last.
Rewards are clipped to [-1, 1] by this wrapper when `clip_reward=True` (the emulator itself
always returns raw scores, so the episode returns in `info` stay unclipped).

Autoreset ("next-step", gymnasium 1.x): when a game ends at step t (terminated or
truncated), the observation of step t is the true last frame; the next call to `step`
ignores its actions, resets those games and returns the first observation of the new game
with reward 0 and terminated = truncated = False. `info` marks every step with
- `first[e]`: the returned observation starts a game (an autoreset step);
- `valid[e]`: (obs_t, a_t) -> obs_{t+1} was a real transition (`valid == ~first`); a
  replay buffer must not store the transition of an autoreset step.
After `reset()` every environment is at a first observation.

Episodic life (`episodic_life=True`, the Nature DQN convention): a lost life is reported as
`terminated` (so the agent does not bootstrap through it) but the game goes on with no
reset; ale-py's own `episodic_life` flag would restart the whole game on each lost life,
so this wrapper uses its `life_loss_info` signal instead. `info["episode_done"]` and the
returns always refer to whole games.

Serve after a lost life (`serve=True`): the env presses FIRE on reset only, so in Breakout the
ball stays off after a lost life until the agent presses FIRE; a greedy policy that never
does waits for epsilon to serve (~400 agent steps per life at epsilon 0.01, measured by
`experiments.atari_probe`). With `serve=True` the step right after a lost life (the game
going on) executes FIRE in place of the agent's action, as OpenAI baselines'
`FireResetEnv` under `EpisodicLifeEnv` serves every life; `info["action"]` always holds the
executed actions, so a replay buffer stores what was done. Games without FIRE ignore it.

Emulator state save/restore: ale-py 0.12's vector interface exposes no cloneState /
restoreState (only reset/send/recv), so these envs cannot be checkpointed; a resumed run
must re-seed them and start new games. `qrl.envs.atari_python.AtariPyEnv` (same interface,
one emulator per game in Python) can.
"""

from __future__ import annotations

import os
import re
from collections.abc import Mapping
from functools import cache
from pathlib import Path
from types import MappingProxyType
from typing import Any

import numpy as np

from qrl.envs.common import (
    ClosingEnv,
    EpisodeTracker,
    HostStep,
    check_actions,
    env_seeds,
)
from qrl.errors import ConfigError

__all__ = ["ClosingEnv", "EpisodeTracker", "check_actions", "env_seeds"]  # re-exported

OBS_SHAPE: tuple[int, int, int] = (84, 84, 4)
_SUFFIX = re.compile(r"(noframeskip|deterministic)?(-v\d+)?$")


def _all_rom_ids() -> list[str]:
    """Every ROM id that ale-py knows (installed or not)."""
    from ale_py import roms

    return sorted(roms.get_all_rom_ids())


def _compact(name: str) -> str:
    """Lower-case a game name and drop gym prefixes/suffixes, underscores and dashes."""
    s = name.strip().lower()
    s = s.removeprefix("ale/")
    s = _SUFFIX.sub("", s)
    return re.sub(r"[\s_\-]", "", s)


def _build_games() -> Mapping[str, str]:
    """Map the lower-case names a user may give (`ms_pacman`, `mspacman`) to ROM ids."""
    games: dict[str, str] = {}
    for rom in _all_rom_ids():
        games[rom] = rom
        games.setdefault(rom.replace("_", ""), rom)
    return MappingProxyType(games)


ATARI_GAMES: Mapping[str, str] = _build_games()
"""Lower-case game names (ROM ids and the same without underscores) -> ale-py ROM ids."""


class RomNotInstalledError(ConfigError):
    """A known Atari game whose ROM file is missing."""


def _roms_dir() -> Path:
    """The folder ale-py loads ROMs from (`ALE_ROMS_DIR` or the package's own)."""
    if env_dir := os.environ.get("ALE_ROMS_DIR"):
        return Path(env_dir)
    from ale_py import roms

    return Path(roms.__file__).parent


def rom_id(game: str) -> str:
    """The ale-py ROM id of a game name such as 'pong', 'Breakout' or 'ALE/MsPacman-v5'."""
    if not isinstance(game, str):
        raise ConfigError(f"game must be a string such as 'pong', got {game!r}")
    rom = ATARI_GAMES.get(_compact(game))
    if rom is not None:
        return rom
    raise ConfigError(f"unknown Atari game {game!r}; valid names: {', '.join(_all_rom_ids())}")


def installed_games() -> list[str]:
    """ROM ids whose ROM file is present, sorted."""
    folder = _roms_dir()
    return [rom for rom in _all_rom_ids() if (folder / f"{rom}.bin").is_file()]


def check_game(game: str) -> str:
    """Return the ROM id of `game`; ValueError if unknown, RomNotInstalledError if missing."""
    rom = rom_id(game)
    path = _roms_dir() / f"{rom}.bin"
    if not path.is_file():
        raise RomNotInstalledError(
            f"the ROM for {game!r} ({rom}.bin) is not installed: reinstall ale-py>=0.9 "
            f"(it ships the ROMs) or set ALE_ROMS_DIR to a folder that holds {rom}.bin"
        )
    return rom


def _rom_path(rom: str) -> Path:
    """Path of an installed ROM, with ale-py's checksum test turned into one clear line."""
    from ale_py import roms

    try:
        path = roms.get_rom_path(rom)
    except OSError as err:
        first = str(err).splitlines()[0]
        raise RomNotInstalledError(
            f"the ROM {rom}.bin is not usable ({first}); reinstall ale-py"
        ) from None
    if path is None:
        raise RomNotInstalledError(f"ale-py does not support the ROM {rom!r}; reinstall ale-py")
    return Path(path)


@cache
def _n_actions_rom(rom: str, full_action_space: bool) -> int:
    """Size of a ROM's minimal (or full) action set."""
    import ale_py

    ale_py.ALEInterface.setLoggerMode(ale_py.LoggerMode.Error)
    ale = ale_py.ALEInterface()
    ale.loadROM(str(_rom_path(rom)))
    actions = ale.getLegalActionSet() if full_action_space else ale.getMinimalActionSet()
    return len(actions)


def n_actions(game: str, full_action_space: bool = False) -> int:
    """Number of actions of `game` (minimal action set unless `full_action_space`)."""
    return _n_actions_rom(check_game(game), bool(full_action_space))


def fire_action(game: str) -> int | None:
    """FIRE's index in the game's minimal action set (the runs' action space), or None."""
    from ale_py import Action, ALEInterface, LoggerMode

    ALEInterface.setLoggerMode(LoggerMode.Error)
    ale = ALEInterface()
    ale.loadROM(str(_rom_path(check_game(game))))
    actions = list(ale.getMinimalActionSet())
    return actions.index(Action.FIRE) if Action.FIRE in actions else None


def check_game_options(num_envs: Any, sticky: float, frame_skip: int, noop_max: int,
                       max_episode_frames: int) -> None:
    """One-line ConfigErrors for impossible Atari env options (shared by both env kinds and
    the CLIs that build them)."""
    if not isinstance(num_envs, int | np.integer) or num_envs < 1:
        raise ConfigError(f"num_envs must be a positive integer, got {num_envs!r}")
    if not 0.0 <= float(sticky) <= 1.0:
        raise ConfigError(f"sticky (repeat-action probability) must be in [0, 1], got {sticky}")
    if frame_skip < 1 or noop_max < 0 or max_episode_frames < 1:
        raise ConfigError("frame_skip and max_episode_frames must be >= 1, noop_max >= 0")


def step_info(tracker: EpisodeTracker, raw: np.ndarray, game_over: np.ndarray,
              first: np.ndarray, lives: np.ndarray, frames: np.ndarray,
              clip_reward: bool) -> tuple[np.ndarray, dict[str, np.ndarray]]:
    """A step's (possibly clipped) float32 rewards and its info dict (both env kinds)."""
    info = tracker.update(raw, game_over, first)
    info.update(raw_reward=raw, lives=np.asarray(lives).astype(np.int32),
                episode_frame_number=np.asarray(frames).astype(np.int32))
    reward = np.clip(raw, -1.0, 1.0) if clip_reward else raw
    return reward.astype(np.float32), info


class AtariVecEnv(ClosingEnv):
    """E Atari games with DeepMind preprocessing; numpy in, numpy out (see module doc)."""

    def __init__(
        self,
        game: str,
        num_envs: int,
        seed: int = 0,
        sticky: float = 0.0,
        clip_reward: bool = True,
        episodic_life: bool = False,
        serve: bool = False,
        noop_max: int = 30,
        frame_skip: int = 4,
        max_episode_frames: int = 108_000,
        use_fire_reset: bool = True,
        full_action_space: bool = False,
        num_threads: int = 0,
    ) -> None:
        """Build the vector env; call `reset()` before the first `step`."""
        check_game_options(num_envs, sticky, frame_skip, noop_max, max_episode_frames)
        if num_threads < 0:
            raise ValueError(f"num_threads must be >= 0, got {num_threads}")
        from ale_py.vector_env import AtariVectorEnv

        self.game = game
        self.rom = check_game(game)
        _rom_path(self.rom)
        self.num_envs = int(num_envs)
        self.seed = int(seed)
        self.clip_reward = bool(clip_reward)
        self.episodic_life = bool(episodic_life)
        self.observation_shape = OBS_SHAPE
        self._env = AtariVectorEnv(
            self.rom,
            self.num_envs,
            num_threads=int(num_threads),
            max_num_frames_per_episode=int(max_episode_frames),
            repeat_action_probability=float(sticky),
            full_action_space=bool(full_action_space),
            img_height=OBS_SHAPE[0],
            img_width=OBS_SHAPE[1],
            grayscale=True,
            stack_num=OBS_SHAPE[2],
            frameskip=int(frame_skip),
            maxpool=True,
            noop_max=int(noop_max),
            episodic_life=False,
            life_loss_info=self.episodic_life,
            reward_clipping=False,
            use_fire_reset=bool(use_fire_reset),
        )
        self.n_actions = int(self._env.single_action_space.n)
        self._fire = fire_action(game) if serve else None
        self._serve = np.zeros(self.num_envs, bool)  # a life was lost last step
        self._tracker = EpisodeTracker(self.num_envs)
        self._lives = np.zeros(self.num_envs, np.int64)
        self._frames = np.zeros(self.num_envs, np.int64)
        self._was_reset = False

    def reset(self, seed: int | None = None) -> np.ndarray:
        """New games everywhere, seeded by `seed` (first call: the constructor's seed)."""
        seeds = env_seeds(self.seed if seed is None else seed, self.num_envs)
        if self._was_reset and seed is None:
            seeds = np.full(self.num_envs, -1, np.int64)  # continue the emulators' RNG
        obs, info = self._env.reset(seed=seeds)
        self._tracker.reset()
        self._serve[:] = False
        self._lives = np.asarray(info["lives"], np.int64)
        self._frames = np.asarray(info["episode_frame_number"], np.int64)
        self._was_reset = True
        return _channels_last(obs)

    def step(self, actions: Any) -> HostStep:
        """Act in every env; returns (obs, reward, terminated, truncated, info) arrays."""
        if not self._was_reset:
            raise ValueError("call reset() before step()")
        a = check_actions(actions, self.num_envs, self.n_actions)
        if self._fire is not None:
            a = np.where(self._serve, self._fire, a).astype(a.dtype)
        obs, raw, terminated, truncated, ale_info = self._env.step(a)
        raw = np.asarray(raw, np.float32)
        terminated = np.asarray(terminated, bool)
        truncated = np.asarray(truncated, bool)
        lives = np.asarray(ale_info["lives"], np.int64)
        frames = np.asarray(ale_info["episode_frame_number"], np.int64)
        first = self._tracker.pending_reset | (frames < self._frames)
        if self.episodic_life:
            game_over = truncated | (terminated & ((lives == 0) | (lives >= self._lives)))
        else:
            game_over = terminated | truncated
        reward, info = step_info(self._tracker, raw, game_over, first, lives, frames,
                                 self.clip_reward)
        info["action"] = a
        if self._fire is not None:
            self._serve = ~first & ~game_over & (lives < self._lives)
        self._lives, self._frames = lives, frames
        return HostStep(_channels_last(obs), reward, terminated, truncated, info)

    def close(self) -> None:
        """Release the emulators."""
        self._env.close()


def _channels_last(obs: np.ndarray) -> np.ndarray:
    """[E, 4, 84, 84] -> a fresh contiguous [E, 84, 84, 4] uint8 array."""
    return np.ascontiguousarray(np.moveaxis(obs, 1, -1), dtype=np.uint8)


def make_atari(
    game: str,
    num_envs: int,
    seed: int = 0,
    sticky: float = 0.0,
    clip_reward: bool = True,
    episodic_life: bool = False,
    serve: bool = False,
    **kwargs: Any,
) -> AtariVecEnv:
    """E preprocessed Atari games; kwargs: noop_max, frame_skip, max_episode_frames, ..."""
    return AtariVecEnv(
        game,
        num_envs,
        seed=seed,
        sticky=sticky,
        clip_reward=clip_reward,
        episodic_life=episodic_life,
        serve=serve,
        **kwargs,
    )

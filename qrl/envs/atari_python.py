"""Atari games with one ALE emulator per game in Python, so runs can checkpoint the games.

`AtariPyEnv` has the interface and info keys of `qrl.envs.atari.AtariVecEnv` (next-step
autoreset, `first` / `valid` / `episode_done` flags, raw returns, optional episodic life)
and the same DeepMind preprocessing, written here in numpy: up to `noop_max` no-op starts,
FIRE after a reset where the game has it, frame skip with a max over the last two frames,
84x84 grey by area averaging, a stack of the last 4 frames (zeros before a game's first
frame), the minimal action set and a frame limit per game. With the same seeds and no-op
starts off it reproduces the C++ vector env step for step (rewards, flags, returns) and its
frames up to the resize's rounding (tested), except the last frame of a truncated game. The
no-op counts come from numpy generators, so a run keeps one env kind from start to end.

What it adds: `get_state()` returns every emulator (`cloneState(include_rng=True)`, as its
serialized bytes), the no-op random generators, the frame stacks and the episode counters
as a JSON-able dict with no pickles,
and `set_state(state)` puts them back, so a resumed run continues its games exactly.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from qrl.envs.atari import OBS_SHAPE, _rom_path, check_game, check_game_options, step_info
from qrl.envs.common import (
    ClosingEnv,
    EpisodeTracker,
    HostStep,
    array_to_json,
    bytes_to_text,
    check_actions,
    env_seeds,
    json_to_array,
    json_to_rng,
    rng_to_json,
    text_to_bytes,
)

SCREEN = (210, 160)


def area_matrix(n_in: int, n_out: int) -> np.ndarray:
    """[n_out, n_in] weights averaging each output cell's share of the input (area resize)."""
    scale = n_in / n_out
    m = np.zeros((n_out, n_in), np.float32)
    for i in range(n_out):
        lo, hi = i * scale, (i + 1) * scale
        for j in range(int(np.floor(lo)), min(n_in, int(np.ceil(hi)))):
            m[i, j] = (min(hi, j + 1) - max(lo, j)) / scale
    return m


_ROWS = area_matrix(SCREEN[0], OBS_SHAPE[0])
_COLS = area_matrix(SCREEN[1], OBS_SHAPE[1]).T.copy()


def downsample(screen: np.ndarray) -> np.ndarray:
    """A 210x160 grey screen -> 84x84 uint8 by area averaging."""
    out = _ROWS @ screen.astype(np.float32) @ _COLS
    return np.clip(np.rint(out), 0, 255).astype(np.uint8)


class AtariPyEnv(ClosingEnv):
    """E Atari games, one `ale_py.ALEInterface` each; numpy in, numpy out (module doc)."""

    def __init__(self, game: str, num_envs: int, seed: int = 0, sticky: float = 0.0,
                 clip_reward: bool = True, episodic_life: bool = False, serve: bool = False,
                 noop_max: int = 30,
                 frame_skip: int = 4, max_episode_frames: int = 108_000,
                 use_fire_reset: bool = True) -> None:
        check_game_options(num_envs, sticky, frame_skip, noop_max, max_episode_frames)
        import ale_py

        self.game, self.rom = game, check_game(game)
        path = str(_rom_path(self.rom))
        self.num_envs, self.seed = int(num_envs), int(seed)
        self.clip_reward, self.episodic_life = bool(clip_reward), bool(episodic_life)
        self.noop_max, self.frame_skip = int(noop_max), int(frame_skip)
        self.max_episode_frames = int(max_episode_frames)
        self.observation_shape = OBS_SHAPE
        ale_py.ALEInterface.setLoggerMode(ale_py.LoggerMode.Error)
        self._ales = []
        for s in env_seeds(self.seed, self.num_envs):
            ale = ale_py.ALEInterface()
            ale.setInt("random_seed", int(s))
            ale.setFloat("repeat_action_probability", float(sticky))
            ale.loadROM(path)
            self._ales.append(ale)
        self._actions = list(self._ales[0].getMinimalActionSet())
        self.n_actions = len(self._actions)
        self._fire = ale_py.Action.FIRE in self._actions and use_fire_reset
        # serve: FIRE in place of the agent's action right after a lost life (atari.py doc)
        self._serve_action = (self._actions.index(ale_py.Action.FIRE)
                              if serve and ale_py.Action.FIRE in self._actions else None)
        self._serve = np.zeros(self.num_envs, bool)
        self._rngs = [np.random.default_rng(s) for s in env_seeds(self.seed + 1, self.num_envs)]
        self._stack = np.zeros((self.num_envs, *OBS_SHAPE), np.uint8)
        self._lives = np.zeros(self.num_envs, np.int64)
        self._tracker = EpisodeTracker(self.num_envs)
        self._screens = np.zeros((self.num_envs, 2, *SCREEN), np.uint8)
        self._was_reset = False

    def _frame(self, e: int, action: Any) -> float:
        """Frame skip with a max over the last two screens; pushes the frame, returns reward.
        A game that ends inside the skip keeps the screens it had (as the C++ env does)."""
        ale, reward, screens = self._ales[e], 0.0, self._screens[e]
        for k in range(self.frame_skip):
            reward += ale.act(action)
            if ale.game_over():
                break
            if k >= self.frame_skip - 2:
                ale.getScreenGrayscale(screens[k - self.frame_skip + 2])
        frame = downsample(screens.max(axis=0) if self.frame_skip > 1 else screens[1])
        self._stack[e] = np.concatenate([self._stack[e, ..., 1:], frame[..., None]], axis=-1)
        return reward

    def _new_game(self, e: int) -> None:
        """reset_game, random no-ops, FIRE; the stack is zeros then the first frame."""
        from ale_py import Action

        ale = self._ales[e]
        ale.reset_game()
        for _ in range(int(self._rngs[e].integers(1, self.noop_max + 1)) if self.noop_max else 0):
            ale.act(Action.NOOP)
            if ale.game_over():
                ale.reset_game()
        if self._fire:
            ale.act(Action.FIRE)
        ale.getScreenGrayscale(self._screens[e, 1])
        self._screens[e, 0] = self._screens[e, 1]
        self._stack[e] = 0
        self._stack[e, ..., -1] = downsample(self._screens[e, 1])
        self._lives[e] = ale.lives()
        self._serve[e] = False

    def reset(self, seed: int | None = None) -> np.ndarray:
        """New games everywhere; `seed` re-seeds the no-op generators."""
        if seed is not None:
            self._rngs = [np.random.default_rng(s) for s in env_seeds(seed + 1, self.num_envs)]
        for e in range(self.num_envs):
            self._new_game(e)
        self._tracker.reset()
        self._was_reset = True
        return self._stack.copy()

    def step(self, actions: Any) -> HostStep:
        """Act in every env; returns (obs, reward, terminated, truncated, info) arrays."""
        if not self._was_reset:
            raise ValueError("call reset() before step()")
        a = check_actions(actions, self.num_envs, self.n_actions)
        if self._serve_action is not None:
            a = np.where(self._serve, self._serve_action, a).astype(a.dtype)
        first = self._tracker.pending_reset.copy()
        raw = np.zeros(self.num_envs, np.float32)
        terminated = np.zeros(self.num_envs, bool)
        truncated = np.zeros(self.num_envs, bool)
        game_over = np.zeros(self.num_envs, bool)
        for e in range(self.num_envs):
            if first[e]:
                self._new_game(e)
                continue
            ale = self._ales[e]
            raw[e] = self._frame(e, self._actions[a[e]])
            lives, over = ale.lives(), ale.game_over()
            truncated[e] = not over and ale.getEpisodeFrameNumber() >= self.max_episode_frames
            terminated[e] = over or (self.episodic_life and lives < self._lives[e])
            game_over[e] = over or truncated[e]
            self._serve[e] = self._serve_action is not None and not game_over[e] and \
                lives < self._lives[e]
            self._lives[e] = lives
        frames = [ale.getEpisodeFrameNumber() for ale in self._ales]
        reward, info = step_info(self._tracker, raw, game_over, first, self._lives, frames,
                                 self.clip_reward)
        info["action"] = a
        return HostStep(self._stack.copy(), reward, terminated, truncated, info)

    def get_state(self) -> dict[str, Any]:
        """Everything needed to continue these games exactly, as a JSON-able dict."""
        if not self._was_reset:
            raise ValueError("call reset() before get_state()")
        return {"ale": [bytes_to_text(ale.cloneState(include_rng=True).serialize())
                        for ale in self._ales],
                "rngs": [rng_to_json(r.bit_generator.state) for r in self._rngs],
                "stack": array_to_json(self._stack), "lives": self._lives.tolist(),
                "serve": self._serve.tolist(),
                "tracker": self._tracker.state()}

    def set_state(self, state: dict[str, Any]) -> np.ndarray:
        """Restore `get_state()`'s dict (plain bytes, arrays and JSON: nothing is unpickled);
        returns the current observations. ValueError on a state in another format."""
        import ale_py

        if len(state.get("ale", ())) != self.num_envs:
            raise ValueError(f"the saved env state holds {len(state.get('ale', ()))} games, "
                             f"this run has {self.num_envs}; resume with the same --seeds/--envs")
        try:  # ale-py raises SystemError / RuntimeError on damaged bytes
            snapshots = [ale_py.ALEState(text_to_bytes(text)) for text in state["ale"]]
        except (SystemError, RuntimeError) as err:
            raise ValueError(f"a saved emulator state is damaged ({err})") from None
        rngs = [json_to_rng(text) for text in state["rngs"]]
        stack = json_to_array(state["stack"])
        if stack.shape != self._stack.shape:
            raise ValueError(f"saved frame stacks of shape {stack.shape}, expected "
                             f"{self._stack.shape}")
        for ale, snapshot in zip(self._ales, snapshots, strict=True):
            try:
                ale.restoreState(snapshot)
            except (SystemError, RuntimeError) as err:
                raise ValueError(f"a saved emulator state is damaged ({err})") from None
        for rng, saved in zip(self._rngs, rngs, strict=True):
            rng.bit_generator.state = saved
        self._stack = stack.astype(np.uint8)
        self._lives = np.asarray(state["lives"], np.int64)
        self._serve = np.asarray(state.get("serve", [False] * self.num_envs), bool)
        self._tracker.restore(state["tracker"])
        self._was_reset = True
        return self._stack.copy()

    def close(self) -> None:
        """Release the emulators."""
        self._ales = []

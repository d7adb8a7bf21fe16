"""Random play's return on an Atari game, over many games: the baseline a learning curve is
read against (a run's own first episodes are a handful, at a decaying epsilon)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from qrl.envs.atari import make_atari


def standard_error(x: np.ndarray) -> float:
    """The standard error of the mean of x (nan for fewer than 2 values)."""
    n = len(x)
    return float(np.std(x, ddof=1) / np.sqrt(n)) if n > 1 else float("nan")


@dataclass(frozen=True)
class RandomPlay:
    """Scores of `games` finished games of uniformly random actions."""

    game: str
    sticky: float
    returns: np.ndarray   # [games] raw scores (the env's episode_return, as in the runs' metrics)
    lengths: np.ndarray   # [games] agent steps

    @property
    def mean(self) -> float:
        return float(self.returns.mean())

    @property
    def stderr(self) -> float:
        return standard_error(self.returns)

    @property
    def median_length(self) -> float:
        return float(np.median(self.lengths))

    def to_dict(self) -> dict:
        return {"game": self.game, "sticky": self.sticky, "games": int(len(self.returns)),
                "mean_return": self.mean, "stderr": self.stderr,
                "median_length": self.median_length,
                "returns": self.returns.tolist()}


def random_play(game: str, games: int, envs: int = 8, seed: int = 0,
                sticky: float = 0.0) -> RandomPlay:
    """Play `games` full games (all lives) with uniformly random actions in `envs` parallel
    emulators, the training runs' preprocessing (noop starts, frame skip 4, FIRE at reset);
    the first `games` games to finish are kept.  Deterministic given `seed`."""
    if games < 1 or envs < 1:
        raise ValueError(f"games and envs must be >= 1, got {games} and {envs}")
    env = make_atari(game, envs, seed=seed, sticky=sticky, clip_reward=True)
    rng = np.random.default_rng(seed)
    returns: list[float] = []
    lengths: list[int] = []
    try:
        env.reset()
        while len(returns) < games:
            info = env.step(rng.integers(env.n_actions, size=envs)).info
            for e in np.flatnonzero(info["episode_done"]):
                returns.append(float(info["episode_return"][e]))
                lengths.append(int(info["episode_length"][e]))
    finally:
        env.close()
    return RandomPlay(game, float(sticky), np.asarray(returns[:games]),
                      np.asarray(lengths[:games]))

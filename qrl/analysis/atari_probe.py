"""Where an Atari policy's steps go: the serve after a lost life, or waiting for it.

In Breakout the env presses FIRE when a game starts (`use_fire_reset`), but after a lost
life the ball stays off the screen until the agent presses FIRE again. A policy whose greedy
action at that moment is not FIRE waits for epsilon's random actions to serve: at epsilon
0.01 and 4 actions, ~400 agent steps per lost life, scoring nothing. `probe` plays a policy
and counts, per game, the lost lives after which play went on (serves) and the agent steps
from each such loss to the first FIRE (waits). Uniformly random play waits 3 steps per
serve on average (failures before a 1-in-4 success).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from qrl.analysis.random_play import standard_error
from qrl.envs.atari import OBS_SHAPE, fire_action, make_atari, n_actions
from qrl.errors import ConfigError
from qrl.models.qnetwork import make_q_network
from qrl.train.checkpoint import Checkpoints
from qrl.train.config import RunConfig

QFunction = Callable[[np.ndarray], np.ndarray]
"""obs [E, 84, 84, 4] uint8 -> Q-values [E, n_actions]."""


@dataclass(frozen=True)
class Probe:
    """`games` finished games of one policy (all lives, raw scores)."""

    game: str
    epsilon: float
    returns: np.ndarray   # [G] raw score of each game
    lengths: np.ndarray   # [G] agent steps
    serves: np.ndarray    # [G] lost lives after which the game went on
    waits: np.ndarray     # [G] agent steps from those losses to the next FIRE, summed
    actions: np.ndarray   # [n_actions] how often each action was taken (all steps played)
    q_std: float = float("nan")  # std of Q over the states played, mean over actions (a
    #                              dead network answers every state alike: 0); nan: random

    @property
    def mean_return(self) -> float:
        return float(self.returns.mean())

    @property
    def stderr(self) -> float:
        return standard_error(self.returns)

    @property
    def wait_per_serve(self) -> float:
        return float(self.waits.sum() / max(int(self.serves.sum()), 1))

    @property
    def wait_fraction(self) -> float:
        """The share of all agent steps spent waiting to serve."""
        return float(self.waits.sum() / max(int(self.lengths.sum()), 1))

    def to_dict(self) -> dict:
        return {"game": self.game, "epsilon": self.epsilon, "games": int(len(self.returns)),
                "mean_return": self.mean_return, "stderr": self.stderr,
                "mean_length": float(self.lengths.mean()),
                "serves_per_game": float(self.serves.mean()),
                "wait_per_serve": self.wait_per_serve, "wait_fraction": self.wait_fraction,
                "q_std": self.q_std,
                "action_share": (self.actions / max(int(self.actions.sum()), 1)).tolist(),
                "returns": self.returns.tolist(), "lengths": self.lengths.tolist(),
                "serves": self.serves.tolist(), "waits": self.waits.tolist()}


def probe(q_function: QFunction | None, game: str, games: int, envs: int = 8, seed: int = 0,
          epsilon: float = 0.01, sticky: float = 0.0, **env_options) -> Probe:
    """Play `games` games epsilon-greedily on `q_function` (None: uniformly random play) in
    `envs` parallel emulators with the runs' preprocessing; the first `games` to finish are
    kept. Deterministic given `seed`. `env_options` go to `make_atari`."""
    if games < 1 or envs < 1:
        raise ValueError(f"games and envs must be >= 1, got {games} and {envs}")
    if not 0.0 <= epsilon <= 1.0:
        raise ConfigError(f"--epsilon must be in [0, 1], got {epsilon}")
    fire = fire_action(game)
    if fire is None:
        raise ConfigError(f"{game} has no FIRE action; the serve probe needs one")
    env = make_atari(game, envs, seed=seed, sticky=sticky, clip_reward=False, **env_options)
    rng = np.random.default_rng(seed)
    n = env.n_actions
    done_games: list[tuple[float, int, int, int]] = []
    actions_taken = np.zeros(n, np.int64)
    q_sum, q_sq, q_count = np.zeros(n), np.zeros(n), 0
    pending = np.zeros(envs, bool)       # a life was lost and no FIRE since
    serves = np.zeros(envs, np.int64)
    waits = np.zeros(envs, np.int64)
    try:
        obs = env.reset()
        lives = None
        first = np.ones(envs, bool)
        while len(done_games) < games:
            explore = rng.random(envs) < epsilon
            random_actions = rng.integers(n, size=envs)
            if q_function is None:
                actions = random_actions
            else:
                q = np.asarray(q_function(obs), np.float64)[:, :n]
                greedy = q.argmax(axis=1)
                q_sum, q_sq, q_count = q_sum + q.sum(0), q_sq + (q * q).sum(0), q_count + envs
                actions = np.where(explore, random_actions, greedy)
            counted = ~first                   # an autoreset step ignores its action
            np.add.at(actions_taken, actions[counted], 1)
            waiting = pending & counted
            waits += waiting & (actions != fire)
            pending &= ~(waiting & (actions == fire))
            ts = env.step(actions)
            info = ts.info
            now = np.asarray(info["lives"])
            ended = np.asarray(info["episode_done"], bool)
            first = np.asarray(info["first"], bool)
            if lives is not None:
                lost = ~first & ~ended & (now < lives)
                pending |= lost
                serves += lost
            lives = now
            for e in np.flatnonzero(ended):
                done_games.append((float(info["episode_return"][e]),
                                   int(info["episode_length"][e]), int(serves[e]),
                                   int(waits[e])))
            pending[ended] = False
            serves[ended] = 0
            waits[ended] = 0
            obs = ts.obs
    finally:
        env.close()
    r, length, s, w = (np.asarray(x) for x in zip(*done_games[:games], strict=True))
    q_std = float("nan")
    if q_count:
        mean = q_sum / q_count
        q_std = float(np.sqrt(np.maximum(q_sq / q_count - mean**2, 0.0)).mean())
    return Probe(game, float(epsilon), r, length, s, w, actions_taken, q_std)


def load_q_function(run_dir: str | Path, seed: int = 0) -> tuple[QFunction, dict]:
    """The online network of seed `seed` from a run folder's newest checkpoint, as a jitted
    Q-function, and that checkpoint's meta (frames; the run's game, variant and sticky).
    Only the network's parameters are read (JSON config, orbax arrays; no code). A `--shots`
    run is probed with exact readouts."""
    run_dir = Path(run_dir)
    config = RunConfig.load(run_dir)
    if config.env.backend != "atari":
        raise ConfigError(f"{run_dir} is a {config.env.backend} run; the probe plays Atari")
    if not 0 <= seed < config.seeds:
        raise ConfigError(f"run seed {seed}: {run_dir} has seeds 0..{config.seeds - 1} "
                          "(--run-seed)")
    if not (run_dir / "checkpoints").is_dir():  # (opening one would create the folder)
        raise ConfigError(f"no checkpoint in {run_dir}; train the run first")
    model = dataclasses.replace(config.model, shots=None)
    net = make_q_network(model, OBS_SHAPE, n_actions(config.env.name))
    like = jax.eval_shape(lambda k: net.init(k, jnp.zeros((1, *OBS_SHAPE), jnp.uint8)),
                          jax.random.PRNGKey(0))
    like = jax.tree.map(lambda s: jax.ShapeDtypeStruct((config.seeds, *s.shape), s.dtype), like)
    ckpt = Checkpoints(run_dir / "checkpoints")
    try:
        state, meta = ckpt.restore_part({"train": {"params": like}})
    finally:
        ckpt.close()
    params = jax.tree.map(lambda a: a[seed], state["train"]["params"])
    apply = jax.jit(net.apply)
    meta = dict(meta, game=config.env.name, variant=config.model.variant,
                sticky=config.env.sticky)
    return (lambda obs: np.asarray(apply(params, jnp.asarray(obs)))), meta

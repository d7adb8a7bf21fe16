"""Host-side bookkeeping shared by the training loops: logs, returns, checkpoints, results."""

from __future__ import annotations

import json
import time
from collections import deque
from pathlib import Path
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from qrl.errors import ConfigError
from qrl.train.checkpoint import Checkpoints
from qrl.train.config import RunConfig
from qrl.train.control import SaveTimer, progress
from qrl.train.hardware_bill import hardware_bill
from qrl.train.logger import RunLogger
from qrl.train.safe_files import check_tree, write_text

SOLVED_WINDOW = 100
POSTFIX_SEEDS = 8  # seeds whose returns the progress bar lists one by one


class RunBook:
    """Everything a run writes besides its device state: metrics, progress, results."""

    def __init__(self, config: RunConfig, out: Path, meta: dict[str, Any] | None = None) -> None:
        self.config = config
        self.out = Path(out)
        self.meta = dict(meta or {})
        offsets = self.meta.get("offsets")
        if offsets is not None:
            check_counters(self.meta, config.pairs)
        self.logger = RunLogger(self.out, config.pairs, config.tensorboard, offsets)
        check_tree(self.out, "checkpoints")
        self.checkpoints = Checkpoints(self.out / "checkpoints")
        self.timer = SaveTimer(config.checkpoint_minutes)
        self.returns = [deque(maxlen=SOLVED_WINDOW) for _ in range(config.pairs)]
        self.solved_at: list[int | None] = list(self.meta.get("solved_at",
                                                              [None] * config.pairs))
        self.episodes = list(self.meta.get("episodes", [0] * config.pairs))
        self.evals: list[list[float]] = [[] for _ in range(config.pairs)]
        if offsets is not None:
            self._reload_returns()
        self.frames = int(self.meta.get("frames", 0))
        self.wall_before = float(self.meta.get("wall_s", 0.0))
        self.started = time.time()
        self._fps_mark = (time.time(), self.frames)
        self.fps = 0.0
        self.bar = progress(config.total_frames, min(self.frames, config.total_frames),
                            f"{config.variant} {config.env.name}")

    def _reload_returns(self) -> None:
        """The returns and evaluations of the kept records; their episode count must be the
        checkpoint's (else the files and the checkpoint are not of one run)."""
        for k in range(self.config.pairs):
            name = self.out / "metrics" / f"seed{k}.jsonl"
            train = 0
            for n, line in enumerate(self.logger.lines(k), 1):
                try:
                    rec = json.loads(line)
                    kind, value = rec.get("kind"), rec.get("episode_return")
                except (ValueError, AttributeError):
                    raise ConfigError(f"{name} line {n} is not a JSON record; the run folder "
                                      "was altered: start a new run") from None
                if kind == "train":
                    train += 1
                    if value is not None:
                        self.returns[k].append(value)
                elif kind == "eval":
                    self.evals[k].append(value)
            if train != self.episodes[k]:
                raise ConfigError(f"{name} holds {train} training episodes where the "
                                  f"checkpoint counted {self.episodes[k]}; the run folder was "
                                  "altered: start a new run")

    def episode(self, seed: int, frames: int, episode_return: float, length: int,
                extra: dict[str, Any]) -> None:
        """Log one finished training episode."""
        self.returns[seed].append(float(episode_return))
        self.episodes[seed] += 1
        record = {"kind": "train", "frames": frames, "episode": self.episodes[seed],
                  "episode_return": float(episode_return), "episode_length": int(length),
                  **extra}
        self.logger.log(seed, record)
        window = self.returns[seed]
        if (self.solved_at[seed] is None and self.config.env.name.lower().startswith("cartpole")
                and len(window) == SOLVED_WINDOW and np.mean(window) >= 195.0):
            self.solved_at[seed] = frames

    def evaluation(self, frames: int, returns: np.ndarray) -> None:
        """Log one evaluation per seed (mean return over its episodes)."""
        for k in range(self.config.pairs):
            value = float(np.mean(returns[k]))
            self.evals[k].append(value)
            self.logger.log(k, {"kind": "eval", "frames": frames, "episode_return": value,
                                "episodes": int(np.size(returns[k]))})

    def advance(self, frames: int) -> None:
        """Move the progress bar to `frames` (per seed) and refresh its postfix."""
        now = time.time()
        t0, f0 = self._fps_mark
        if now - t0 > 0:
            self.fps = (frames - f0) / (now - t0)  # frames per second, per seed
        self._fps_mark = (now, frames)
        self.bar.update(max(0, min(frames, self.config.total_frames) - self.bar.n))
        recent = [np.mean(list(r)[-10:]) if r else None for r in self.returns]
        self.bar.set_postfix_str(f"fps={self.fps:.0f} return={returns_postfix(recent)}",
                                 refresh=False)
        self.frames = frames

    def wall_s(self) -> float:
        return self.wall_before + time.time() - self.started

    def save_due(self) -> bool:
        """Whether `checkpoint_minutes` of wall time passed since the last save."""
        return self.timer.due()

    def save(self, step: int, state: Any, extra_meta: dict[str, Any]) -> None:
        """Checkpoint the device state with the host counters."""
        meta = {"frames": self.frames, "wall_s": self.wall_s(), "offsets": self.logger.offsets(),
                "episodes": self.episodes, "solved_at": self.solved_at, **extra_meta}
        self.checkpoints.save(step, state, meta)
        self.timer.saved()

    def bill(self, agent: Any) -> dict[str, Any]:
        """The run's hardware bill (`hardware_bill`) from its own counts; `agent` is the
        loop's `Agent` (its network's circuit and shots). CartPole's evaluation steps are
        exact (+1 reward per step: a return is the episode's length); elsewhere bounds."""
        cfg = self.config
        if cfg.algo != "dqn":
            return {"circuit": None, "note": f"no hardware bill for {cfg.algo} runs yet"}
        fps = cfg.env.num_envs * cfg.agent.frame_skip
        steps = -(-min(self.frames, cfg.total_frames) // fps)
        cartpole = cfg.env.name.lower().startswith("cartpole")
        if cartpole:
            eval_steps = [round(sum(e) * cfg.eval_episodes) for e in self.evals]
        else:
            eval_steps = [len(e) * cfg.eval_episodes * cfg.eval_max_steps for e in self.evals]
        net = getattr(agent, "net", None)
        return hardware_bill(cfg.agent, getattr(net, "circuit", None),
                             getattr(net, "shots", None), cfg.env.num_envs, steps,
                             eval_steps, eval_exact=cartpole)

    def finish(self, final_eval: np.ndarray | None, agent: Any = None) -> dict[str, Any]:
        """Write results.json (with the hardware bill of `agent`'s run) and return it."""
        results = {
            "finished": True,
            "variant": self.config.variant,
            "env": self.config.env.name,
            "seeds": self.config.seeds,
            "frames": self.frames,
            "wall_s": round(self.wall_s(), 2),
            "final_eval_return": None if final_eval is None
            else [float(np.mean(r)) for r in final_eval],
            "mean_last100_return": [float(np.mean(r)) if r else None for r in self.returns],
            "episodes": self.episodes,
        }
        if self.config.pairs != self.config.seeds:  # a hyper-parameter grid: lists per pair
            results["pairs"] = self.config.pairs
        if self.config.env.name.lower().startswith("cartpole"):
            results["solved_at_frames"] = self.solved_at
            results["seeds_solved"] = sum(s is not None for s in self.solved_at)
        results["hardware_bill"] = self.bill(agent)
        write_text(self.out, "results.json", json.dumps(results, indent=2) + "\n")
        return results

    def close(self, failing: bool = False) -> None:
        """Close the files and the checkpoint manager, all of them even where one fails (its
        error is raised after, unless `failing`: the run's own error is the one to report)."""
        errors = []
        for close in (self.bar.close, self.logger.close, self.checkpoints.close):
            try:
                close()
            except Exception as err:
                errors.append(err)
        if errors and not failing:
            raise errors[0]


def returns_postfix(recent: list[float | None], listed: int = POSTFIX_SEEDS) -> str:
    """The progress bar's returns: each seed's recent mean ('-' before its first episode)
    up to `listed` seeds; beyond, the median and range of those begun and how many have,
    so that the bar stays one terminal line at 100 seeds."""
    if len(recent) <= listed:
        return "/".join("-" if r is None else f"{r:.1f}" for r in recent)
    begun = np.array([r for r in recent if r is not None])
    if not begun.size:
        return f"- ({len(recent)} seeds)"
    return (f"median {np.median(begun):.1f} [{begun.min():.1f}, {begun.max():.1f}] "
            f"({begun.size}/{len(recent)} seeds)")


def _count(x: Any) -> bool:
    return isinstance(x, int) and not isinstance(x, bool) and x >= 0


def check_counters(meta: dict[str, Any], seeds: int) -> None:
    """The host counters of a checkpoint's sidecar are of the right kinds and sizes (one
    line, `ConfigError`, if not: the sidecar was altered)."""
    checks = {
        "step": _count(meta.get("step", 0)),
        "frames": _count(meta.get("frames", 0)),
        "next_eval": _count(meta.get("next_eval", 0)),
        "episodes": isinstance(meta.get("episodes"), list) and len(meta["episodes"]) == seeds
        and all(_count(e) for e in meta["episodes"]),
        "solved_at": isinstance(meta.get("solved_at", [None] * seeds), list)
        and len(meta.get("solved_at", [None] * seeds)) == seeds
        and all(s is None or _count(s) for s in meta.get("solved_at", [None] * seeds)),
        "wall_s": isinstance(meta.get("wall_s", 0.0), int | float)
        and np.isfinite(meta.get("wall_s", 0.0)) and meta.get("wall_s", 0.0) >= 0,
    }
    bad = [name for name, ok in checks.items() if not ok]
    if bad:
        raise ConfigError(f"the checkpoint's saved {', '.join(bad)} "
                          f"({', '.join(str(meta.get(b))[:40] for b in bad)}) are not valid "
                          f"counters for {seeds} seed(s); the run folder was altered: start a "
                          "new run")


def diverged_seeds(loss: np.ndarray, params: Any) -> list[int]:
    """Seeds whose TD losses [S, ...] (sums over updates) or parameters are NaN/inf."""
    loss = np.asarray(loss, np.float64).reshape(np.shape(loss)[0], -1)
    ok = np.asarray(_finite_per_seed(params)) & np.isfinite(loss).all(axis=1)
    return [k for k in range(ok.shape[0]) if not ok[k]]


@jax.jit
def _finite_per_seed(params: Any) -> jax.Array:
    """[S] True where every parameter of that seed is finite."""
    leaves = [jnp.isfinite(x).reshape(x.shape[0], -1).all(axis=1)
              for x in jax.tree.leaves(params)]
    return jnp.stack(leaves).all(axis=0)

"""A run's whole config: one frozen dataclass, printed and saved with the run."""

from __future__ import annotations

import dataclasses
import json
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qrl.agents.config import DDQNConfig
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig
from qrl.train.seed_axis import SEED_AXES

BACKENDS = ("jax", "atari", "gymnasium")
ATARI_ENVS = ("vector", "python")


@dataclass(frozen=True)
class EnvConfig:
    """Which environment, how many copies per seed, and its options."""

    name: str = "CartPole-v1"
    backend: str = "jax"          # "jax" (gymnax, fully jitted) | "atari" | "gymnasium"
    num_envs: int = 1             # parallel environments per seed
    sticky: float = 0.0           # Atari repeat-action probability (Machado et al.: 0.25)
    clip_reward: bool = True      # Atari reward clipping to [-1, 1]
    max_episode_steps: int | None = None  # override the env's time limit
    atari_env: str = "vector"     # "vector" (ale-py's C++ env) | "python" (resumes games exactly)
    episodic_life: bool = False   # Atari: a lost life is terminal for the TD target (Nature DQN)
    serve: bool = False           # Atari: FIRE right after a lost life (baselines' FireReset)
    actions: tuple[int, ...] = ()  # Atari: the minimal-set actions the agent uses (): all
    noop_max: int = 30            # Atari: up to this many no-op actions at a game's start


@dataclass(frozen=True)
class RunConfig:
    """Everything a run depends on; `total_frames` counts emulator frames (env steps for
    CartPole/MinAtar, where frame_skip = 1) per seed."""

    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    agent: DDQNConfig = field(default_factory=DDQNConfig)
    seeds: int = 1
    seed: int = 0                 # seed k uses PRNGKey(seed) folded with k
    total_frames: int = 100_000
    chunk_steps: int = 1_000      # agent steps per jitted chunk (the logging granularity)
    eval_every_frames: int = 0    # 0: evaluate only at the end
    eval_episodes: int = 10
    eval_max_steps: int = 27_000  # agent steps per evaluation episode at most
    checkpoint_every_chunks: int = 10
    checkpoint_minutes: float = 15.0  # also checkpoint after this much wall time (0: off)
    tensorboard: bool = True
    seed_axis: str = "auto"       # auto | vmap | map | unroll: host-loop updates (seed_axis.py)
    buffer_note: str = ""         # how the replay size was chosen (Atari: --buffer auto's line)
    grid_lr: tuple[float, ...] = ()  # learning rates trained side by side (hyper_axis.py)
    grid_reward_scale: tuple[float, ...] = ()  # reward scales trained side by side

    @property
    def pairs(self) -> int:
        """Length of the vmapped axis: (value, seed) pairs of a grid, else the seeds."""
        from qrl.train.hyper_axis import pair_count

        return pair_count(self)

    @property
    def variant(self) -> str:
        return self.model.variant

    def to_dict(self) -> dict[str, Any]:
        d = dataclasses.asdict(self)
        d["variant"] = self.model.variant
        if self.grid_lr or self.grid_reward_scale:
            from qrl.train.hyper_axis import grid_rows

            d["grid"] = grid_rows(self)  # pair k -> its lr, reward scale and seed index
        else:
            del d["grid_lr"], d["grid_reward_scale"]  # a run without a grid: as before
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunConfig:
        d = dict(d)
        d.pop("variant", None)
        d.pop("grid", None)
        for name in ("grid_lr", "grid_reward_scale"):
            d[name] = tuple(d.get(name, ()))
        env = dict(d.pop("env"))
        env["actions"] = tuple(env.get("actions", ()))
        return cls(env=EnvConfig(**env), model=ModelConfig(**d.pop("model")),
                   agent=DDQNConfig(**d.pop("agent")), **d)

    def save(self, out: Path) -> None:
        out.mkdir(parents=True, exist_ok=True)
        (out / "config.json").write_text(json.dumps(self.to_dict(), indent=2) + "\n")

    @classmethod
    def load(cls, out: Path) -> RunConfig:
        path = Path(out) / "config.json"
        if not path.is_file():
            raise ConfigError(f"no run folder at {out} (missing config.json); check the path")
        try:
            return cls.from_dict(json.loads(path.read_text()))
        except ConfigError:
            raise
        except (json.JSONDecodeError, TypeError, KeyError, ValueError) as err:
            raise ConfigError(f"{path} is not a qrl run config ({err}); start a new run") from None

    def check(self) -> None:
        """One-line errors for impossible settings."""
        if self.seeds < 1:
            raise ConfigError(f"--seeds must be at least 1, got {self.seeds}")
        if self.total_frames < 1:
            raise ConfigError(f"--frames/--steps must be positive, got {self.total_frames}")
        if self.env.backend not in BACKENDS:
            raise ConfigError(f"unknown env backend {self.env.backend!r}; valid: {BACKENDS}")
        if self.env.atari_env not in ATARI_ENVS:
            raise ConfigError(f"unknown --atari-env {self.env.atari_env!r}; valid: "
                             f"{', '.join(ATARI_ENVS)}")
        if self.seed_axis not in SEED_AXES:
            raise ConfigError(f"unknown --seed-axis {self.seed_axis!r}; valid: "
                             f"{', '.join(SEED_AXES)}")
        if self.grid_lr and self.agent.lr_schedule != "constant":
            raise ConfigError("several --lr values train with constant learning rates; "
                              "drop --lr-end (or give one --lr)")
        if any(not v > 0 for v in self.grid_lr + self.grid_reward_scale):
            raise ConfigError("--lr and --reward-scale values must be > 0")
        if self.env.actions and self.env.serve:
            raise ConfigError("--serve presses FIRE; it cannot be used with --actions reduced")
        if self.env.num_envs < 1:
            raise ConfigError(f"--envs must be at least 1, got {self.env.num_envs}")
        if self.chunk_steps < 1 or self.checkpoint_every_chunks < 1:
            raise ConfigError("chunk_steps and checkpoint_every_chunks must be positive")
        if self.checkpoint_minutes < 0:
            raise ConfigError(f"--checkpoint-minutes must be >= 0, got {self.checkpoint_minutes}")

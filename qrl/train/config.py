"""A run's whole config: one frozen dataclass, printed and saved with the run.

config.json holds only the fields that apply to the run (no lr_end under a constant learning
rate, no Atari options in a CartPole run, ...): a RunConfig keeps the defaults in those
fields (`canonical`), so loading the file back gives the same RunConfig.  What the run
resolved at its start (backend, device, versions, commit) is saved beside it under the
top-level key "resolved", which `from_dict` ignores."""

from __future__ import annotations

import dataclasses
import json
import os
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from qrl.agents.config import DDQNConfig
from qrl.agents.layer_groups import GROUPS as LAYER_GROUPS
from qrl.agents.layer_groups import group_rates
from qrl.agents.ppo.config import PPOConfig
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig
from qrl.train.disk import naming
from qrl.train.seed_axis import SEED_AXES
from qrl.train.validate import (
    INT32_MAX,
    MAX_CHUNK,
    MAX_FRAMES,
    MAX_LAYERS,
    SEED_LIMIT,
    check_types,
    in_range,
    max_seeds,
)

BACKENDS = ("jax", "atari", "gymnasium")
ALGOS = ("dqn", "ppo")
"""Learning algorithms: DQN (the agent is a DDQNConfig) or PPO (a PPOConfig)."""
PPO_RUN_FIELDS = ("num_envs", "total_timesteps")
"""PPOConfig fields the run sets (env.num_envs, total_frames): left out of config.json."""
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

    def __post_init__(self) -> None:
        check_types(self, "env")


ATARI_ONLY = ("sticky", "clip_reward", "atari_env", "episodic_life", "serve", "actions",
              "noop_max")
"""EnvConfig fields only an Atari run reads."""


def unused_agent_fields(agent: DDQNConfig) -> tuple[str, ...]:
    """The DDQNConfig fields `agent`'s own choices leave unread."""
    unused = []
    if agent.lr_schedule == "constant":
        unused += ["lr_end", "lr_decay_frames"]
    unused += ["epsilon_decay"] if agent.epsilon_schedule == "linear" else ["epsilon_duration"]
    if agent.target_update == "hard":
        unused.append("tau")
    if agent.target_update == "soft":
        unused.append("target_period")
    unused += [f"lr_{g}" for g in LAYER_GROUPS if getattr(agent, f"lr_{g}") is None]
    return tuple(unused)


def unused_env_fields(env: EnvConfig) -> tuple[str, ...]:
    """The EnvConfig fields a run on `env`'s backend leaves unread."""
    return () if env.backend == "atari" else ATARI_ONLY


def _defaults(obj: Any, names: tuple[str, ...]) -> Any:
    """`obj` with the fields `names` reset to their class defaults."""
    fields = {f.name: f.default for f in dataclasses.fields(obj) if f.name in names}
    return dataclasses.replace(obj, **fields) if fields else obj


RENAMED = {("agent", "lr_start"): "learning_rate", (None, "grid_lr"): "grid_learning_rate"}
"""Saved fields' old names ((part, old name): new name): a config.json written before the
rename still loads (docs/metrics.md lists them)."""


def renamed(d: Any) -> Any:
    """A saved config (`to_dict`'s form) with its fields' old names replaced by the new
    ones (`RENAMED`); a name given both ways keeps the new one's value, the old dropped."""
    if not isinstance(d, dict):
        return d
    d = dict(d)
    for (part, old), new in RENAMED.items():
        where = d if part is None else d.get(part)
        if isinstance(where, dict) and old in where:
            where = dict(where)
            value = where.pop(old)
            where.setdefault(new, value)
            if part is None:
                d = where
            else:
                d[part] = where
    return d


@dataclass(frozen=True)
class RunConfig:
    """Everything a run depends on; `total_frames` counts emulator frames (env steps for
    CartPole/MinAtar, where frame_skip = 1) per seed."""

    env: EnvConfig = field(default_factory=EnvConfig)
    model: ModelConfig = field(default_factory=ModelConfig)
    agent: DDQNConfig | PPOConfig = field(default_factory=DDQNConfig)
    algo: str = "dqn"             # "dqn" (agent: DDQNConfig) | "ppo" (agent: PPOConfig)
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
    grid_learning_rate: tuple[float, ...] = ()  # rates trained side by side (hyper_axis.py)
    grid_reward_scale: tuple[float, ...] = ()  # reward scales trained side by side

    @property
    def pairs(self) -> int:
        """Length of the vmapped axis: (value, seed) pairs of a grid, else the seeds."""
        from qrl.train.hyper_axis import pair_count

        return pair_count(self)

    def __post_init__(self) -> None:
        """Types checked; fields that do not apply to this run hold their defaults."""
        check_types(self, "config")
        check_types(self.model, "model")
        object.__setattr__(self, "env", _defaults(self.env, unused_env_fields(self.env)))
        if self.algo not in ALGOS:
            raise ConfigError(f"unknown algo {self.algo!r}; valid: {', '.join(ALGOS)}")
        if self.algo == "ppo":
            object.__setattr__(self, "agent", self._ppo_agent())
        elif not isinstance(self.agent, DDQNConfig):
            raise ConfigError("a DQN run's agent is a DDQNConfig (a PPOConfig goes with algo "
                              "ppo)")
        else:
            object.__setattr__(self, "agent", _defaults(self.agent,
                                                        unused_agent_fields(self.agent)))
        if self.env.backend == "jax":  # the seed axis is the host loop's
            object.__setattr__(self, "seed_axis", "auto")

    def _ppo_agent(self) -> PPOConfig:
        """The PPO agent with the run's envs and budget (PPO_RUN_FIELDS)."""
        agent = PPOConfig() if self.agent == DDQNConfig() else self.agent
        if not isinstance(agent, PPOConfig):
            raise ConfigError("a PPO run's agent is a PPOConfig (a DDQNConfig goes with algo "
                              "dqn)")
        check_types(agent, "agent")
        if self.env.backend != "jax":
            raise ConfigError(f"--algo ppo runs on the JAX envs (CartPole-v1, MinAtar), not "
                              f"on the {self.env.backend} backend; drop --env")
        if isinstance(self.total_frames, int) and isinstance(self.env.num_envs, int) and \
                self.total_frames < self.env.num_envs * agent.num_steps:
            raise ConfigError(f"--steps {self.total_frames} is less than one PPO rollout "
                              f"(--envs {self.env.num_envs} x --num-steps {agent.num_steps} = "
                              f"{self.env.num_envs * agent.num_steps} env steps); raise "
                              "--steps or lower --num-steps")
        return dataclasses.replace(agent, num_envs=self.env.num_envs,
                                   total_timesteps=self.total_frames)

    @property
    def frame_skip(self) -> int:
        """Emulator frames per agent step (PPO runs on the JAX envs: 1)."""
        return self.agent.frame_skip if self.algo == "dqn" else 1

    @property
    def variant(self) -> str:
        return self.model.variant

    def to_dict(self) -> dict[str, Any]:
        """The run's config as saved: only the fields that apply to it."""
        d = dataclasses.asdict(self)
        for name in unused_env_fields(self.env):
            d["env"].pop(name)
        for name in (unused_agent_fields(self.agent) if self.algo == "dqn" else PPO_RUN_FIELDS):
            d["agent"].pop(name)
        if self.algo == "dqn":
            d.pop("algo")  # as before PPO: an old run's config.json and history still agree
        if self.env.backend == "jax":
            d.pop("seed_axis")
        if not self.buffer_note:
            d.pop("buffer_note")
        d["variant"] = self.model.variant
        if self.grid_learning_rate or self.grid_reward_scale:
            from qrl.train.hyper_axis import grid_rows

            d["grid"] = grid_rows(self)  # pair k -> its lr, reward scale and seed index
        else:
            del d["grid_learning_rate"], d["grid_reward_scale"]  # a run without a grid: as before
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> RunConfig:
        """A RunConfig from `to_dict`'s form (a missing field takes its default; an unknown
        field or a wrong type is a ConfigError); the top-level "resolved" is ignored; a
        field's old name (`RENAMED`) reads as its new one."""
        return cls._from_dict(renamed(d))

    @classmethod
    def _from_dict(cls, d: dict[str, Any]) -> RunConfig:
        if not isinstance(d, dict):
            raise ConfigError(f"a run config must be a JSON object, got {type(d).__name__}")
        d = dict(d)
        d.pop("variant", None)
        d.pop("resolved", None)
        d.pop("grid", None)
        for name in ("grid_learning_rate", "grid_reward_scale"):
            if isinstance(d.get(name), list):
                d[name] = tuple(d[name])
        parts = {}
        algo = d.get("algo", "dqn")  # a config.json written before PPO: a DQN run
        agent_kind = PPOConfig if algo == "ppo" else DDQNConfig
        for name, kind in (("env", EnvConfig), ("model", ModelConfig), ("agent", agent_kind)):
            part = d.pop(name, {})
            if not isinstance(part, dict):
                raise ConfigError(f"config {name!r} must be a JSON object, got {part!r}")
            if name == "env" and isinstance(part.get("actions"), list):
                part = {**part, "actions": tuple(part["actions"])}
            if kind is PPOConfig:
                if isinstance(part.get("group_lrs"), list):
                    part = {**part, "group_lrs": tuple(tuple(g) if isinstance(g, list) else g
                                                       for g in part["group_lrs"])}
                if set(part) & set(PPO_RUN_FIELDS):
                    raise ConfigError(f"agent {', '.join(sorted(set(part) & set(PPO_RUN_FIELDS)))}"
                                      " of a PPO run come from env.num_envs and total_frames;"
                                      " edit those instead")
            known = {f.name for f in dataclasses.fields(kind)}
            unknown = sorted(set(part) - known)
            if unknown:
                raise ConfigError(f"unknown {name} field(s) {', '.join(unknown)} in the config")
            parts[name] = kind(**part)
        unknown = sorted(set(d) - {f.name for f in dataclasses.fields(cls)})
        if unknown:
            raise ConfigError(f"unknown config field(s) {', '.join(unknown)}")
        return cls(**parts, **d)

    def save(self, out: Path, resolved: dict[str, Any] | None = None) -> None:
        """Write config.json (with `resolved` under its own key when given)."""
        out.mkdir(parents=True, exist_ok=True)
        d = self.to_dict()
        if resolved:
            d["resolved"] = resolved
        fd = os.open(out / "config.json",
                     os.O_WRONLY | os.O_CREAT | os.O_TRUNC | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
        with naming(out / "config.json"), os.fdopen(fd, "w") as f:
            f.write(json.dumps(d, indent=2) + "\n")

    @classmethod
    def load(cls, out: Path) -> RunConfig:
        path = Path(out) / "config.json"
        if path.is_symlink():
            raise ConfigError(f"{path} is a symbolic link; a run folder's files must be plain "
                              "files")
        if not path.is_file():
            raise ConfigError(f"no run folder at {out} (missing config.json); check the path")
        try:
            return cls.from_dict(json.loads(path.read_text()))
        except RecursionError:
            raise ConfigError(f"{path} is nested too deeply to be a qrl run config; fix it "
                              "or start a new run") from None
        except (json.JSONDecodeError, TypeError, KeyError, ValueError) as err:
            first = str(err).splitlines()[0] if str(err) else type(err).__name__
            raise ConfigError(f"{path} is not a valid qrl run config: {first}; fix it or "
                              "start a new run") from None

    def check(self) -> None:
        """One-line errors for impossible settings (ranges; types are checked on creation)."""
        in_range("seeds (--seeds)", self.seeds, 1, max_seeds(),
                 hint=" (each seed holds files open; run more seeds as separate runs)")
        in_range("seed (--seed)", self.seed, 0, SEED_LIMIT - self.seeds * self.env.num_envs,
                 hint=" (seed + seeds x envs must stay in the 31-bit PRNG seed range)")
        in_range("total_frames (--frames/--steps)", self.total_frames, 1, MAX_FRAMES)
        in_range("chunk_steps (--chunk)", self.chunk_steps, 1, MAX_CHUNK,
                 hint=" (a chunk's outputs are held in memory at once)")
        in_range("eval_every_frames (--eval-every)", self.eval_every_frames, 0, MAX_FRAMES,
                 hint=" (0: evaluate only at the end)")
        in_range("eval_episodes", self.eval_episodes, 1, 10_000)
        in_range("eval_max_steps (--eval-max-steps)", self.eval_max_steps, 1, MAX_FRAMES)
        in_range("checkpoint_every_chunks", self.checkpoint_every_chunks, 1, MAX_FRAMES)
        in_range("checkpoint_minutes (--checkpoint-minutes)", self.checkpoint_minutes, 0,
                 hint=" (0: off)")
        in_range("env.num_envs (--envs)", self.env.num_envs, 1, 4_096)
        in_range("env.sticky (--sticky)", self.env.sticky, 0.0, 1.0)
        if self.env.max_episode_steps is not None:
            in_range("env.max_episode_steps", self.env.max_episode_steps, 1, MAX_FRAMES)
        if self.algo == "dqn":
            self._check_dqn()
        else:
            self._check_ppo()
        if self.model.shots is not None:
            in_range("model.shots (--shots)", self.model.shots, 1, INT32_MAX,
                     hint=" (shot counts are 32-bit)")
        in_range("model.layers (--layers)", self.model.layers, 1, MAX_LAYERS,
                 hint=" (deeper circuits do not fit in memory to build and compile)")
        if self.env.backend not in BACKENDS:
            raise ConfigError(f"unknown env backend {self.env.backend!r}; valid: {BACKENDS}")
        if self.env.atari_env not in ATARI_ENVS:
            raise ConfigError(f"unknown --atari-env {self.env.atari_env!r}; valid: "
                             f"{', '.join(ATARI_ENVS)}")
        if self.seed_axis not in SEED_AXES:
            raise ConfigError(f"unknown --seed-axis {self.seed_axis!r}; valid: "
                             f"{', '.join(SEED_AXES)}")
        if self.algo == "dqn" and self.grid_learning_rate and group_rates(self.agent):
            raise ConfigError("per-layer rates (--lr-trunk/--lr-angles/--lr-circuit/--lr-head/"
                              "--lr-input-scale/--lr-output-scale) take one --lr; give one "
                              "value or drop them")
        if (self.algo == "dqn" and self.grid_learning_rate
                and self.agent.lr_schedule != "constant"):
            raise ConfigError("several --lr values train with constant learning rates; "
                              "drop --lr-end (or give one --lr)")
        if any(not v > 0 for v in self.grid_learning_rate + self.grid_reward_scale):
            raise ConfigError("--lr and --reward-scale values must be > 0")
        if self.env.actions and self.env.serve:
            raise ConfigError("--serve presses FIRE; it cannot be used with --actions reduced")

    def _check_dqn(self) -> None:
        """The DQN agent's ranges."""
        a = self.agent
        for name, flag in (("target_period", "--target-period"), ("train_freq", "--train-freq"),
                           ("batch_size", "--batch-size"),
                           ("buffer_size", "--buffer-size/--buffer"),
                           ("learning_starts", "--learning-starts"),
                           ("epsilon_duration", "--epsilon-steps"),
                           ("lr_decay_frames", "--lr-end's decay")):
            in_range(f"agent.{name} ({flag})", getattr(a, name),
                     0 if name == "learning_starts" else 1, INT32_MAX,
                     hint=" (the jitted loop counts it in 32 bits)")
        in_range("agent.frame_skip", a.frame_skip, 1, 1_000)

    def _check_ppo(self) -> None:
        """The PPO agent's ranges and what PPO does not take."""
        a = self.agent
        in_range("agent.num_steps (--num-steps)", a.num_steps, 1, MAX_CHUNK,
                 hint=" (the rollout buffer holds them at once)")
        in_range("agent.update_epochs (--update-epochs)", a.update_epochs, 1, 10_000)
        if self.grid_reward_scale:
            raise ConfigError("--reward-scale is DQN's; --algo ppo does not take it")
        if self.grid_learning_rate and a.group_lrs:
            raise ConfigError("per-group PPO rates take one --lr; give one value or drop them")
        if self.model.shots is not None:
            raise ConfigError("--shots is not supported by PPO yet (its actor and critic read "
                              "exact expectations); drop --shots")

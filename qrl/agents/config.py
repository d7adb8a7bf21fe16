"""Double DQN settings: the paper's protocol by default, the released code's by `released()`.

Units are written into each field's name or comment, because three clocks are in play:
emulator frames, agent steps (one action = `frame_skip` frames = one stored transition per
env) and updates (one gradient step every `train_freq` agent steps).

What the paper leaves open follows Dopamine's DQN defaults (`dqn.gin`): train every 4 agent
steps, target network copied every 8,000 agent steps (= 2,000 updates at `train_freq` 4),
learning starts after 20,000 transitions are stored, evaluation epsilon 0.001.
"""

from __future__ import annotations

import dataclasses
from typing import Literal

from qrl.errors import ConfigError

TargetKind = Literal["double", "dqn"]
LossKind = Literal["mse", "huber"]
LrScheduleKind = Literal["linear", "constant"]
TargetUpdateKind = Literal["hard", "soft", "soft+hard"]
EpsilonScheduleKind = Literal["multiplicative", "linear"]
OptimizerKind = Literal["adam", "rmsprop"]

CHOICES: dict[str, tuple[str, ...]] = {
    "target": ("double", "dqn"),
    "loss": ("mse", "huber"),
    "lr_schedule": ("linear", "constant"),
    "target_update": ("hard", "soft", "soft+hard"),
    "epsilon_schedule": ("multiplicative", "linear"),
    "optimizer": ("adam", "rmsprop"),
}
"""The allowed values of each choice field (the CLIs' `choices` read them from here)."""


@dataclasses.dataclass(frozen=True)
class DDQNConfig:
    """Frozen (hashable) Double DQN settings, usable as a `jax.jit` static argument."""

    gamma: float = 0.99
    batch_size: int = 32
    buffer_size: int = 1_000_000  # transitions (= frames for the frame buffer), per seed
    target: TargetKind = "double"  # "double": online argmax, target evaluates; "dqn": max
    loss: LossKind = "mse"  # "mse": (q - y)^2; "huber": delta 1
    learning_rate: float = 1e-3  # also the constant learning rate when lr_schedule="constant"
    lr_end: float = 1e-4
    lr_decay_frames: int = 10_000_000  # emulator frames over which lr goes linearly to lr_end
    lr_schedule: LrScheduleKind = "linear"
    target_update: TargetUpdateKind = "hard"  # "soft+hard": soft each update, hard every period
    target_period: int = 2_000  # updates between hard copies (Dopamine: 8,000 agent steps)
    tau: float = 0.001  # soft update: target <- tau * online + (1 - tau) * target
    train_freq: int = 4  # agent steps per update
    learning_starts: int = 20_000  # stored transitions (agent steps) before the first update
    epsilon_schedule: EpsilonScheduleKind = "multiplicative"
    epsilon_start: float = 1.0
    epsilon_end: float = 0.01  # the floor (multiplicative) or the final value (linear)
    epsilon_decay: float = 0.99  # multiplicative: epsilon *= decay after each episode
    epsilon_duration: int = 500_000  # linear: agent steps (actions) from start to end
    eval_epsilon: float = 0.001
    max_grad_norm: float | None = None  # clip gradients by global norm when set
    optimizer: OptimizerKind = "adam"  # "rmsprop": centered, decay 0.95 (Dopamine's DQN)
    optimizer_eps: float | None = None  # Adam/RMSProp epsilon (None: optax's default)
    frame_skip: int = 4  # emulator frames per agent step
    reward_scale: float = 1.0  # rewards multiplied by this before the TD target (docs/model.md §8)
    # Adam/RMSProp rates per layer group (qrl/agents/layer_groups.py); None: learning_rate's
    # schedule. A set one follows the same schedule, scaled by lr_<group> / learning_rate.
    lr_trunk: float | None = None    # the encoder's layers before its last Dense
    lr_angles: float | None = None   # the encoder's last Dense (the encoding angles)
    lr_circuit: float | None = None  # circuit weights (and input/output scales)
    lr_head: float | None = None     # the Dense layer on the readouts (classical: the last)
    lr_input_scale: float | None = None   # input scales (None: lr_circuit's rate)
    lr_output_scale: float | None = None  # output scales (None: lr_circuit's rate)

    def __post_init__(self) -> None:
        """Reject wrong types, unknown choices and out-of-range numbers with one clear line."""
        from qrl.train.validate import check_types, in_range

        check_types(self, "agent")
        for name, allowed in CHOICES.items():
            value = getattr(self, name)
            if value not in allowed:
                raise ConfigError(f"DDQNConfig.{name}={value!r}; use one of {allowed}")
        positive = ("batch_size", "buffer_size", "lr_decay_frames", "target_period",
                    "train_freq", "epsilon_duration", "frame_skip")
        for name in positive:
            if int(getattr(self, name)) <= 0:
                raise ConfigError(f"DDQNConfig.{name}={getattr(self, name)}; it must be > 0")
        if not 0.0 <= self.gamma <= 1.0:
            raise ConfigError(f"DDQNConfig.gamma={self.gamma}; it must be in [0, 1]")
        if not 0.0 < self.tau <= 1.0:
            raise ConfigError(f"DDQNConfig.tau={self.tau}; it must be in (0, 1]")
        if self.learning_starts < 0:
            raise ConfigError(f"DDQNConfig.learning_starts={self.learning_starts}; use >= 0")
        if not self.reward_scale > 0:
            raise ConfigError(f"DDQNConfig.reward_scale={self.reward_scale}; it must be > 0")
        if self.max_grad_norm is not None and self.max_grad_norm <= 0:
            raise ConfigError(f"DDQNConfig.max_grad_norm={self.max_grad_norm}; use > 0 or None")
        for name in ("learning_rate", "lr_end"):
            in_range(f"agent.{name} (--lr/--lr-end)", getattr(self, name), 0.0, lo_open=True)
        for name in ("lr_trunk", "lr_angles", "lr_circuit", "lr_head", "lr_input_scale",
                     "lr_output_scale"):
            if getattr(self, name) is not None:
                in_range(f"agent.{name} (--{name.replace('_', '-')})", getattr(self, name),
                         0.0, lo_open=True)
        for name in ("epsilon_start", "epsilon_end", "eval_epsilon"):
            in_range(f"agent.{name}", getattr(self, name), 0.0, 1.0)
        if self.epsilon_schedule == "multiplicative":
            in_range("agent.epsilon_decay", self.epsilon_decay, 0.0, 1.0, lo_open=True)
        if self.optimizer_eps is not None:
            in_range("agent.optimizer_eps", self.optimizer_eps, 0.0, lo_open=True)

    @classmethod
    def paper(cls, **overrides) -> DDQNConfig:
        """The paper's protocol (the defaults), with optional field overrides."""
        return cls(**overrides)

    @classmethod
    def released(cls, **overrides) -> DDQNConfig:
        """The authors' released code: plain DQN target, lr 3e-4, linear epsilon, soft+hard."""
        values = dict(
            target="dqn",
            lr_schedule="constant",
            learning_rate=3e-4,
            lr_end=3e-4,
            epsilon_schedule="linear",
            epsilon_start=1.0,
            epsilon_end=0.02,
            epsilon_duration=500_000,
            target_update="soft+hard",
            tau=0.001,
            target_period=10_000,
        )
        values.update(overrides)
        return cls(**values)

    @classmethod
    def dopamine(cls, **overrides) -> DDQNConfig:
        """Dopamine's DQN (`dqn.gin`, Castro et al. 2018): plain DQN target, Huber loss,
        centered RMSProp lr 2.5e-4 (decay 0.95, eps 1e-5), epsilon linear 1 -> 0.01 over
        250,000 agent steps, target copied every 8,000 agent steps, 20,000 transitions
        before learning, replay 1M. A known-good recipe to tell "the paper's
        hyper-parameters" from "a defect in the pipeline"."""
        values = dict(
            target="dqn",
            loss="huber",
            optimizer="rmsprop",
            optimizer_eps=1e-5,
            lr_schedule="constant",
            learning_rate=2.5e-4,
            lr_end=2.5e-4,
            epsilon_schedule="linear",
            epsilon_start=1.0,
            epsilon_end=0.01,
            epsilon_duration=250_000,
            target_update="hard",
            target_period=2_000,
        )
        values.update(overrides)
        return cls(**values)

    @classmethod
    def freinberger(cls, **overrides) -> DDQNConfig:
        """Freinberger et al.'s Pong protocol (docs/model.md §8): plain DQN target, MSE, gamma 0.99,
        constant Adam (a rate per layer group with --lr-trunk/--lr-angles/--lr-circuit/
        --lr-head), replay 100k, batch 64, an update per
        4 agent steps, 20k random agent steps first, target copied every 2,000 updates,
        epsilon linear 1.0 -> 0.01 over 250k agent steps."""
        values = dict(
            target="dqn",
            loss="mse",
            gamma=0.99,
            optimizer="adam",
            lr_schedule="constant",
            learning_rate=1e-4,
            lr_end=1e-4,
            buffer_size=100_000,
            batch_size=64,
            train_freq=4,
            learning_starts=20_000,
            target_update="hard",
            target_period=2_000,
            epsilon_schedule="linear",
            epsilon_start=1.0,
            epsilon_end=0.01,
            epsilon_duration=250_000,
        )
        values.update(overrides)
        return cls(**values)

    def frames_per_update(self) -> int:
        """Emulator frames per gradient update: train_freq agent steps of frame_skip frames."""
        return self.train_freq * self.frame_skip

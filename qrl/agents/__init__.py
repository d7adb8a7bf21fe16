"""Agents: replay buffers, Double DQN targets and update, exploration schedules."""

from qrl.agents import frame_buffer, schedules, targets, transition_buffer, update
from qrl.agents.config import DDQNConfig
from qrl.agents.transition_buffer import Transition
from qrl.agents.update import (
    TrainState,
    init_train_state,
    make_lr_schedule,
    make_optimizer,
    make_update,
)

__all__ = [
    "DDQNConfig",
    "TrainState",
    "Transition",
    "frame_buffer",
    "init_train_state",
    "make_lr_schedule",
    "make_optimizer",
    "make_update",
    "schedules",
    "targets",
    "transition_buffer",
    "update",
]

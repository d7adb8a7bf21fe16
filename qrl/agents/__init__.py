"""Agents: the Double DQN agent, replay buffers, targets and update, exploration schedules."""

from qrl.agents import buffers, dqn, frame_buffer, schedules, targets, transition_buffer, update
from qrl.agents.buffers import Buffer, make_buffer
from qrl.agents.config import DDQNConfig
from qrl.agents.dqn import Agent, AgentState, make_agent
from qrl.agents.transition_buffer import Transition
from qrl.agents.update import (
    TrainState,
    init_train_state,
    make_lr_schedule,
    make_optimizer,
    make_update,
)

__all__ = [
    "Agent",
    "AgentState",
    "Buffer",
    "DDQNConfig",
    "buffers",
    "dqn",
    "make_agent",
    "make_buffer",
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

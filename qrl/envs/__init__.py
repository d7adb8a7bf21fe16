"""Environments: Atari (ale-py), pure-JAX gymnax envs, host-side gymnasium CartPole.

Names are imported on first use, so the gymnax path (CartPole, MinAtar) never imports
ale-py or gymnasium."""

from __future__ import annotations

import importlib
from typing import Any

_WHERE = {
    "ATARI_GAMES": ("atari", "ATARI_GAMES"),
    "AtariVecEnv": ("atari", "AtariVecEnv"),
    "RomNotInstalledError": ("atari", "RomNotInstalledError"),
    "atari_n_actions": ("atari", "n_actions"),
    "check_game": ("atari", "check_game"),
    "installed_games": ("atari", "installed_games"),
    "make_atari": ("atari", "make_atari"),
    "rom_id": ("atari", "rom_id"),
    "CartPoleVecEnv": ("gymnasium_cartpole", "CartPoleVecEnv"),
    "make_cartpole": ("gymnasium_cartpole", "make_cartpole"),
    "JAX_ENVS": ("jax_envs", "JAX_ENVS"),
    "JaxEnv": ("jax_envs", "JaxEnv"),
    "JaxEnvState": ("jax_envs", "JaxEnvState"),
    "JaxStep": ("jax_envs", "JaxStep"),
    "jax_n_actions": ("jax_envs", "n_actions"),
    "make_jax_env": ("jax_envs", "make_jax_env"),
    "observation_shape": ("jax_envs", "observation_shape"),
    "HostEnv": ("common", "HostEnv"),
    "HostStep": ("common", "HostStep"),
    "SavableEnv": ("common", "SavableEnv"),
}

__all__ = sorted(_WHERE)


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module 'qrl.envs' has no attribute {name!r}")
    module, attr = _WHERE[name]
    return getattr(importlib.import_module(f"qrl.envs.{module}"), attr)

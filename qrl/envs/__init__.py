"""Environments: Atari (ale-py vector env), pure-JAX gymnax envs, host-side CartPole."""

from qrl.envs.atari import (
    ATARI_GAMES,
    AtariVecEnv,
    RomNotInstalledError,
    check_game,
    installed_games,
    make_atari,
    rom_id,
)
from qrl.envs.atari import n_actions as atari_n_actions
from qrl.envs.gymnasium_cartpole import CartPoleVecEnv, make_cartpole
from qrl.envs.jax_envs import (
    JAX_ENVS,
    JaxEnv,
    JaxEnvState,
    make_jax_env,
    observation_shape,
)
from qrl.envs.jax_envs import n_actions as jax_n_actions

__all__ = [
    "ATARI_GAMES",
    "AtariVecEnv",
    "CartPoleVecEnv",
    "JAX_ENVS",
    "JaxEnv",
    "JaxEnvState",
    "RomNotInstalledError",
    "atari_n_actions",
    "check_game",
    "installed_games",
    "jax_n_actions",
    "make_atari",
    "make_cartpole",
    "make_jax_env",
    "observation_shape",
    "rom_id",
]

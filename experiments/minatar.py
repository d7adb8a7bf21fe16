"""Train a hybrid agent on a MinAtar game (10x10 frames), fully jitted, so the Conv encoder +
circuit path can be seen learning in minutes: `python -m experiments.minatar --variant C5Q`.

`--game` picks asterix, breakout (the default), freeway, seaquest or space_invaders; the
frame's channels and the action count come from gymnax.

`--algo ppo` trains a policy instead (clipped PPO: an actor and a critic of --variant's
model, docs/model.md section 10); `--algo ppo --help` lists its options.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from experiments._cli import guarded, train_or_resume
from experiments.options import (
    Preset,
    agent_config,
    algo_parser,
    grid_options,
    model_config,
    part,
    ppo_agent_config,
)
from qrl.agents.config import DDQNConfig
from qrl.agents.ppo.config import PPOConfig
from qrl.envs.jax_envs import MINATAR_GAMES, minatar_id, n_actions
from qrl.errors import ConfigError
from qrl.models.variants import parse_variant
from qrl.train.config import EnvConfig, RunConfig

# MinAtar DQN settings (Young & Tian 2019), shortened for a CPU.
MINATAR_AGENT = DDQNConfig(
    gamma=0.99, batch_size=32, buffer_size=100_000, target="double", loss="huber",
    learning_rate=1e-3, lr_schedule="constant", target_update="hard", target_period=250,
    train_freq=4, learning_starts=2_000, epsilon_schedule="linear", epsilon_start=1.0,
    epsilon_end=0.05, epsilon_duration=50_000, eval_epsilon=0.001, frame_skip=1,
)


SMALL_FRAME_NETWORKS = ("minatar", "minatar-small", "classical-small")


PRESET = Preset("minatar", protocols={"": MINATAR_AGENT}, defaults={
    "--variant": "C5Q", "--seeds": 3, "--steps": 60_000, "--envs": 4,
    "--out": Path("runs/minatar")}, helps={
    "--game": f"MinAtar game: {', '.join(MINATAR_GAMES)}",
    "--variant": "hybrid {D|C}<qubits>{D|Q}, minatar, minatar-small or classical-small",
    "--steps": "env steps per seed", "--envs": "parallel envs per seed"})
"""MinAtar's options: the table's (experiments/options.py) with these defaults."""


MINATAR_PPO = PPOConfig()  # PureJaxRL's defaults; the envs and steps are the run's

PPO_PRESET = Preset("minatar", algo="ppo", defaults={
    "--variant": "minatar", "--seeds": 3, "--steps": 60_000, "--envs": 4,
    "--out": Path("runs/minatar"), "--lr": MINATAR_PPO.lr}, helps={
    "--game": PRESET.helps["--game"],
    "--variant": "the actor's (and critic's) model: a hybrid {D|C}<qubits>D, minatar, "
                 "minatar-small or classical-small",
    "--steps": "env steps per seed (all envs)", "--envs": "parallel envs per seed"})
"""MinAtar's options under --algo ppo."""

PRESETS = {"dqn": PRESET, "ppo": PPO_PRESET}
PROG = "python -m experiments.minatar"


def parser(algo: str = "dqn") -> argparse.ArgumentParser:
    return PRESETS[algo].parser(PROG, __doc__)


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """The run's frozen config from the parsed flags (checked; bad input: ConfigError)."""
    variant = parse_variant(args.variant)
    if not variant.hybrid and variant.name not in SMALL_FRAME_NETWORKS:
        raise ConfigError(f"MinAtar takes hybrid variants or {', '.join(SMALL_FRAME_NETWORKS)}"
                         f", not {variant.name!r}")
    game = minatar_id(args.game)
    n_actions(game)  # a game the installed gymnax cannot run fails here, before the run
    if getattr(args, "algo", "dqn") == "ppo":
        config = RunConfig(
            env=EnvConfig(name=game, backend="jax", **part(args, PPO_PRESET, "env")),
            model=model_config(args, PPO_PRESET),
            agent=ppo_agent_config(MINATAR_PPO, args, PPO_PRESET), algo="ppo",
            total_frames=args.steps, eval_episodes=10, eval_max_steps=1_000,
            tensorboard=not args.no_tensorboard, **part(args, PPO_PRESET, "run"),
            **grid_options(args))
        config.check()
        return config
    config = RunConfig(
        env=EnvConfig(name=game, backend="jax", **part(args, PRESET, "env")),
        model=model_config(args, PRESET),
        agent=agent_config(MINATAR_AGENT, args, PRESET, args.steps),
        total_frames=args.steps, eval_episodes=10, eval_max_steps=1_000,
        tensorboard=not args.no_tensorboard, **part(args, PRESET, "run"), **grid_options(args))
    config.check()
    return config


def main(argv: list[str] | None = None) -> int:
    p, _ = algo_parser(PRESETS, PROG, __doc__, argv)
    train_or_resume(p, argv, lambda args: (config_from_args(args), args.out, ""))
    return 0


if __name__ == "__main__":
    guarded(main)

"""Train a hybrid agent on a MinAtar game (10x10 frames), fully jitted, so the Conv encoder +
circuit path can be seen learning in minutes: `python -m experiments.minatar --variant C5Q`.

`--game` picks asterix, breakout (the default), freeway, seaquest or space_invaders; the
frame's channels and the action count come from gymnax.
"""

from __future__ import annotations

import argparse
from pathlib import Path

from experiments._cli import guarded, train_or_resume
from experiments.options import Preset, agent_config, grid_options, model_config, part
from qrl.agents.config import DDQNConfig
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


def parser() -> argparse.ArgumentParser:
    return PRESET.parser("python -m experiments.minatar", __doc__)


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """The run's frozen config from the parsed flags (checked; bad input: ConfigError)."""
    variant = parse_variant(args.variant)
    if not variant.hybrid and variant.name not in SMALL_FRAME_NETWORKS:
        raise ConfigError(f"MinAtar takes hybrid variants or {', '.join(SMALL_FRAME_NETWORKS)}"
                         f", not {variant.name!r}")
    game = minatar_id(args.game)
    n_actions(game)  # a game the installed gymnax cannot run fails here, before the run
    config = RunConfig(
        env=EnvConfig(name=game, backend="jax", **part(args, PRESET, "env")),
        model=model_config(args, PRESET),
        agent=agent_config(MINATAR_AGENT, args, PRESET, args.steps),
        total_frames=args.steps, eval_episodes=10, eval_max_steps=1_000,
        tensorboard=not args.no_tensorboard, **part(args, PRESET, "run"), **grid_options(args))
    config.check()
    return config


def main(argv: list[str] | None = None) -> int:
    train_or_resume(parser(), argv, lambda args: (config_from_args(args), args.out, ""))
    return 0


if __name__ == "__main__":
    guarded(main)

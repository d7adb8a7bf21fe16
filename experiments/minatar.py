"""Train a hybrid agent on a MinAtar game (10x10 frames), fully jitted, so the Conv encoder +
circuit path can be seen learning in minutes: `python -m experiments.minatar --variant C5Q`.

`--game` picks asterix, breakout (the default), freeway, seaquest or space_invaders; the
frame's channels and the action count come from gymnax.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
from pathlib import Path

from experiments._cli import (
    RESUME_NOTE,
    Parser,
    add_agent_flags,
    add_conv_flag,
    add_diff_flag,
    add_engine_flag,
    add_resume_flags,
    add_shots_flag,
    agent_from_args,
    description,
    diff_from_args,
    guarded,
    nonnegative,
    positive,
    refuse_changes_on_resume,
    start_run,
)
from experiments._reupload import add_reupload_flags, grid_options, model_options
from qrl.agents.config import DDQNConfig
from qrl.envs.jax_envs import MINATAR_GAMES, minatar_id, n_actions
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig
from qrl.models.variants import parse_variant
from qrl.quantum import ARCHITECTURES
from qrl.quantum.circuit.architectures import SYMBOL_ORDERS
from qrl.train.config import EnvConfig, RunConfig

# MinAtar DQN settings (Young & Tian 2019), shortened for a CPU.
MINATAR_AGENT = DDQNConfig(
    gamma=0.99, batch_size=32, buffer_size=100_000, target="double", loss="huber",
    lr_start=1e-3, lr_schedule="constant", target_update="hard", target_period=250,
    train_freq=4, learning_starts=2_000, epsilon_schedule="linear", epsilon_start=1.0,
    epsilon_end=0.05, epsilon_duration=50_000, eval_epsilon=0.001, frame_skip=1,
)


SMALL_FRAME_NETWORKS = ("minatar", "minatar-small", "classical-small")


def parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m experiments.minatar", description=description(__doc__),
               epilog=RESUME_NOTE)
    p.add_argument("--game", default="breakout",
                   help=f"MinAtar game: {', '.join(MINATAR_GAMES)}")
    p.add_argument("--variant", default="C5Q",
                   help="hybrid {D|C}<qubits>{D|Q}, minatar, minatar-small or classical-small")
    p.add_argument("--arch", default="paper", choices=ARCHITECTURES)
    p.add_argument("--symbol-order", default="circuit", choices=SYMBOL_ORDERS,
                   help="tfq_sorted: the released code's string-sorted symbol binding")
    p.add_argument("--seeds", type=positive, default=3)
    p.add_argument("--seed", type=nonnegative, default=0, help="base seed")
    p.add_argument("--steps", type=positive, default=60_000, help="env steps per seed")
    p.add_argument("--envs", type=positive, default=4, help="parallel envs per seed")
    add_agent_flags(p, MINATAR_AGENT)
    p.add_argument("--buffer-size", type=positive, default=MINATAR_AGENT.buffer_size,
                   help="replay capacity in transitions per seed; one "
                        "of at least --steps never overwrites, so it trains the same")
    p.add_argument("--epsilon-steps", type=positive, default=MINATAR_AGENT.epsilon_duration,
                   help="env steps of the linear epsilon decay 1 -> 0.05")
    p.add_argument("--output-scaling", action="store_true")
    p.add_argument("--qubits", type=positive, help="override the variant's qubit count")
    add_reupload_flags(p)
    add_shots_flag(p)
    add_diff_flag(p)
    add_engine_flag(p)
    add_conv_flag(p)
    p.add_argument("--eval-every", type=nonnegative, default=10_000,
                   help="env steps between evaluations (0: only at the end)")
    p.add_argument("--chunk", type=positive, default=1_000, help="steps per jitted chunk")
    p.add_argument("--out", type=Path, default=Path("runs/minatar"), help="run folder")
    add_resume_flags(p)
    p.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard event files")
    return p


def config_from_args(args: argparse.Namespace) -> RunConfig:
    """The run's frozen config from the parsed flags (checked; bad input: ConfigError)."""
    variant = parse_variant(args.variant)
    if not variant.hybrid and variant.name not in SMALL_FRAME_NETWORKS:
        raise ConfigError(f"MinAtar takes hybrid variants or {', '.join(SMALL_FRAME_NETWORKS)}"
                         f", not {variant.name!r}")
    game = minatar_id(args.game)
    n_actions(game)  # a game the installed gymnax cannot run fails here, before the run
    config = RunConfig(
        env=EnvConfig(name=game, backend="jax", num_envs=args.envs),
        model=ModelConfig(variant=args.variant, arch=args.arch, diff=diff_from_args(args),
                          symbol_order=args.symbol_order,
                          output_scaling=args.output_scaling, shots=args.shots,
                          engine=args.engine, conv=args.conv, qubits=args.qubits,
                          **model_options(args)),
        agent=dataclasses.replace(agent_from_args(MINATAR_AGENT, args, args.steps),
                                  buffer_size=args.buffer_size,
                                  epsilon_duration=args.epsilon_steps),
        seeds=args.seeds,
        seed=args.seed, total_frames=args.steps, chunk_steps=args.chunk,
        eval_every_frames=args.eval_every, eval_episodes=10, eval_max_steps=1_000,
        tensorboard=not args.no_tensorboard, **grid_options(args))
    config.check()
    return config


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if args.resume:
        refuse_changes_on_resume(p, argv, allowed=("--resume", "--from-step"))
        config = RunConfig.load(args.resume)
        out = args.resume
    else:
        config = config_from_args(args)
        out = args.out
    print(json.dumps(start_run(config, out, resume=bool(args.resume),
                        from_step=args.from_step)))
    return 0


if __name__ == "__main__":
    guarded(main)

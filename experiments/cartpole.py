"""Train a hybrid (or classical) DDQN agent on CartPole-v1, the paper's Fig. "Hybrid D5D on
CartPole": `python -m experiments.cartpole --variant D5D --seeds 5`.

The whole loop is jitted (gymnax CartPole inside `lax.scan`, vmapped over seeds);
`--env gymnasium` runs gymnasium's CartPole on the host instead.
"""

from __future__ import annotations

import argparse
import json
from pathlib import Path

from experiments._cli import (
    RESUME_NOTE,
    Parser,
    add_agent_flags,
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
from qrl.errors import ConfigError
from qrl.models.classical import VECTOR_NETWORKS
from qrl.models.qnetwork import ModelConfig
from qrl.models.variants import parse_variant
from qrl.quantum import ARCHITECTURES
from qrl.quantum.circuit.architectures import SYMBOL_ORDERS
from qrl.train.config import EnvConfig, RunConfig

# Settings that learn CartPole within 100k steps (the paper gives none for CartPole): 4 envs
# per seed and one update per 4 transitions (one per vector step).
CARTPOLE_AGENT = DDQNConfig(
    gamma=0.99, batch_size=32, buffer_size=50_000, target="double", loss="mse",
    lr_start=1e-3, lr_schedule="constant", target_update="hard", target_period=125,
    train_freq=4, learning_starts=1_000, epsilon_schedule="linear", epsilon_start=1.0,
    epsilon_end=0.01, epsilon_duration=10_000, eval_epsilon=0.001, frame_skip=1,
)


def parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m experiments.cartpole", description=description(__doc__),
               epilog=RESUME_NOTE)
    p.add_argument("--variant", default="D5D",
                   help="hybrid {D|C}<qubits>{D|Q}, mlp, or mlp-small (the hybrids' trunk)")
    p.add_argument("--arch", default="paper", choices=ARCHITECTURES)
    p.add_argument("--symbol-order", default="circuit", choices=SYMBOL_ORDERS,
                   help="tfq_sorted: the released code's string-sorted symbol binding")
    p.add_argument("--seeds", type=positive, default=5)
    p.add_argument("--seed", type=nonnegative, default=0, help="base seed")
    p.add_argument("--steps", type=positive, default=100_000, help="env steps per seed")
    p.add_argument("--envs", type=positive,
                   help="parallel envs per seed (left out: 4, or 1 with --env gymnasium)")
    p.add_argument("--env", default="jax", choices=["jax", "gymnasium"])
    add_diff_flag(p)
    p.add_argument("--qubits", type=positive, help="override the variant's qubit count")
    p.add_argument("--reupload", action="store_true", help="data re-uploading (--arch paper)")
    p.add_argument("--output-scaling", action="store_true", help="trainable <Z> scaling")
    add_reupload_flags(p)
    add_agent_flags(p, CARTPOLE_AGENT)
    add_shots_flag(p)
    add_engine_flag(p)
    p.add_argument("--eval-every", type=nonnegative, default=10_000,
                   help="env steps between evaluations (0: only at the end)")
    p.add_argument("--chunk", type=positive, default=1_000, help="steps per jitted chunk")
    p.add_argument("--out", type=Path, default=Path("runs/cartpole"), help="run folder")
    add_resume_flags(p)
    p.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard event files")
    return p


def config_from_args(args: argparse.Namespace) -> RunConfig:
    variant = parse_variant(args.variant)
    if not variant.hybrid and variant.name not in VECTOR_NETWORKS:
        raise ConfigError(f"CartPole takes hybrid variants, 'mlp' or 'mlp-small', "
                          f"not {variant.name!r}")
    agent = agent_from_args(CARTPOLE_AGENT, args, args.steps)
    config = RunConfig(
        env=EnvConfig(name="CartPole-v1", backend=args.env,
                      num_envs=args.envs or (4 if args.env == "jax" else 1)),
        model=ModelConfig(variant=args.variant, arch=args.arch, diff=diff_from_args(args),
                          symbol_order=args.symbol_order, shots=args.shots,
                          engine=args.engine, qubits=args.qubits, reupload=args.reupload,
                          output_scaling=args.output_scaling, **model_options(args)),
        agent=agent, seeds=args.seeds, seed=args.seed, total_frames=args.steps,
        chunk_steps=args.chunk, eval_every_frames=args.eval_every, eval_episodes=10,
        eval_max_steps=500, checkpoint_every_chunks=10, tensorboard=not args.no_tensorboard,
        **grid_options(args),
    )
    config.check()
    return config


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if args.resume:
        refuse_changes_on_resume(p, argv, allowed=("--resume", "--from-step"))
        out = args.resume
        config = RunConfig.load(out)
    else:
        out = args.out
        config = config_from_args(args)
    results = start_run(config, out, resume=bool(args.resume),
                        from_step=args.from_step)
    print(json.dumps(results))
    return 0


if __name__ == "__main__":
    guarded(main)

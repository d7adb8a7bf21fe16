"""Train the paper's Double DQN agent on Atari: `python -m experiments.atari --variant D10Q`.

Several seeds train in one process (`--seeds`), vmapped; `--dry-run` builds the model and
prints its parameter counts as one JSON line.  Defaults are the paper's protocol (10M frames,
5 seeds, replay 1M, batch 32, gamma 0.99, Adam 1e-3 -> 1e-4); `--protocol released` uses the
authors' released-code values instead.  Runs shorter than 1M frames scale the replay size
and learning start down (docs/model.md section 4).
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

from experiments._cli import (
    RESUME_NOTE,
    Parser,
    add_conv_flag,
    add_diff_flag,
    add_engine_flag,
    add_layer_lr_flags,
    add_resume_flags,
    add_shots_flag,
    description,
    diff_from_args,
    guarded,
    layer_lrs,
    nonnegative,
    nonnegative_float,
    positive,
    probability,
    refuse_changes_on_resume,
    start_run,
)
from experiments._reupload import (
    add_reupload_flags,
    grid_options,
    model_options,
    positive_float,
)
from qrl.agents.config import DDQNConfig
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig, make_q_network
from qrl.models.variants import parse_variant
from qrl.quantum.circuit.architectures import ARCHITECTURES, SYMBOL_ORDERS
from qrl.train.config import ATARI_ENVS, EnvConfig, RunConfig
from qrl.train.seed_axis import SEED_AXES

ATARI_OBS = (84, 84, 4)
PROTOCOLS = {"paper": DDQNConfig.paper, "released": DDQNConfig.released,
             "dopamine": DDQNConfig.dopamine, "freinberger": DDQNConfig.freinberger}
NO_NOOP_PROTOCOLS = ("freinberger",)  # no no-op starts (docs/model.md section 8)


def buffer_size(text: str) -> int | str:
    """argparse type: "auto" or a positive integer."""
    return "auto" if text == "auto" else positive(text)


def parser() -> argparse.ArgumentParser:
    p = Parser(prog="python -m experiments.atari",
                                description=description(__doc__),
               epilog=RESUME_NOTE)
    p.add_argument("--variant", default="D10Q",
                   help="{D|C}{5|10|15}{D|Q}, classical, nature or classical-small")
    p.add_argument("--arch", default="paper", choices=ARCHITECTURES)
    p.add_argument("--game", default="breakout")
    p.add_argument("--seeds", type=positive, default=5)
    p.add_argument("--seed", type=nonnegative, default=0, help="base seed")
    p.add_argument("--frames", type=positive, default=10_000_000, help="emulator frames/seed")
    p.add_argument("--envs", type=positive, default=1, help="parallel games per seed")
    p.add_argument("--sticky", type=probability, default=0.0, help="repeat-action probability")
    p.add_argument("--episodic-life", action="store_true",
                   help="a lost life ends the TD target's bootstrap (Nature DQN); returns and "
                        "episodes still count whole games")
    p.add_argument("--serve", action="store_true",
                   help="press FIRE right after a lost life (Breakout's serve; OpenAI "
                        "baselines' FireResetEnv); the replay stores the executed action")
    p.add_argument("--atari-env", default="vector", choices=ATARI_ENVS,
                   help="vector: ale-py's C++ env (fastest); python: one emulator per game, "
                        "checkpointed, so --resume continues the games exactly")
    p.add_argument("--protocol", default="paper", choices=list(PROTOCOLS),
                   help="agent hyper-parameters: the paper's, the released code's, "
                        "Dopamine's DQN (RMSProp 2.5e-4, Huber, linear epsilon), or "
                        "freinberger (model.md §8's Pong protocol: MSE, Adam, replay 100k, batch "
                        "64, no no-op starts)")
    p.add_argument("--actions", default="all", choices=["all", "reduced"],
                   help="reduced: the agent picks among NOOP, RIGHT, LEFT (Pong, docs/model.md §8)")
    p.add_argument("--lr", type=positive_float, nargs="+",
                   help="learning rate (default: the protocol's); several values train side "
                        "by side, vmapped with the seeds (constant-rate protocols)")
    add_layer_lr_flags(p)
    p.add_argument("--buffer", type=buffer_size, default="auto",
                   help="replay capacity (frames) per seed, or auto (default): the paper's "
                        "1,000,000 (at most the run's length) where it fits in memory, else "
                        "the largest size that fits")
    p.add_argument("--learning-starts", type=positive, help="transitions before learning")
    add_diff_flag(p)
    add_shots_flag(p)
    add_engine_flag(p)
    add_conv_flag(p)
    p.add_argument("--symbol-order", default="circuit", choices=SYMBOL_ORDERS)
    p.add_argument("--qubits", type=positive, help="override the variant's qubit count")
    p.add_argument("--reupload", action="store_true", help="data re-uploading")
    p.add_argument("--identity-init", action="store_true", help="identity-block init")
    p.add_argument("--output-scaling", action="store_true", help="trainable <Z> scaling")
    add_reupload_flags(p)
    p.add_argument("--eval-every", type=nonnegative, default=0,
                   help="frames between evaluations (0: only at the end)")
    p.add_argument("--eval-episodes", type=positive, default=5)
    p.add_argument("--eval-max-steps", type=positive,
                   help="agent steps per evaluation episode (left out: min(27000, run/4))")
    p.add_argument("--seed-axis", default="auto", choices=SEED_AXES,
                   help="run the seeds' updates batched (vmap) or one by one (map: in a loop, "
                        "unroll: unrolled); auto: on a CPU map for 14+ qubits, unroll for "
                        "conv networks, else vmap")
    p.add_argument("--checkpoint-every", type=positive, default=10_000,
                   help="agent steps between checkpoints")
    p.add_argument("--checkpoint-minutes", type=nonnegative_float, default=15.0,
                   help="also checkpoint after this many minutes of wall time (0: off)")
    p.add_argument("--out", type=Path,
                   help="run folder (left out: runs/<variant>-<game>)")
    add_resume_flags(p)
    p.add_argument("--dry-run", action="store_true", help="build the model, print its sizes")
    p.add_argument("--no-tensorboard", action="store_true", help="no TensorBoard event files")
    return p


def model_config(args: argparse.Namespace) -> ModelConfig:
    parse_variant(args.variant)
    return ModelConfig(variant=args.variant, arch=args.arch, qubits=args.qubits,
                       diff=diff_from_args(args), symbol_order=args.symbol_order,
                       reupload=args.reupload,
                       identity_init=args.identity_init, output_scaling=args.output_scaling,
                       shots=args.shots, engine=args.engine,
                       conv=args.conv, **model_options(args))


def action_subset(args: argparse.Namespace) -> tuple[int, ...]:
    """The minimal-set indices the agent uses: () for all, NOOP/RIGHT/LEFT for reduced."""
    if args.actions == "all":
        return ()
    from qrl.envs.action_subset import ACTION_SETS, action_indices

    return action_indices(args.game, ACTION_SETS[args.actions])


def config_from_args(args: argparse.Namespace) -> RunConfig:
    from qrl.envs.atari import check_game

    check_game(args.game)
    from qrl.train.memory import auto_buffer, available_bytes

    agent = PROTOCOLS[args.protocol]()
    if args.lr:
        agent = dataclasses.replace(agent, lr_start=args.lr[0])
    agent = dataclasses.replace(agent, reward_scale=args.reward_scale[0], **layer_lrs(args))
    steps = -(-args.frames // (agent.frame_skip * args.envs))
    if args.buffer == "auto":
        wanted = min(agent.buffer_size, max(1_000, steps * args.envs))
        try:
            buffer, note = auto_buffer(wanted, args.seeds, args.envs, available_bytes())
        except ValueError as err:  # nothing fits: the user's --seeds are too many
            raise ConfigError(str(err)) from None
    else:
        buffer, note = args.buffer, f"replay buffer: {args.buffer:,} frames per seed (--buffer)"
    starts = args.learning_starts or min(agent.learning_starts, max(32, steps * args.envs // 5))
    agent = dataclasses.replace(agent, buffer_size=buffer, learning_starts=starts,
                                lr_decay_frames=min(agent.lr_decay_frames, args.frames))
    chunk = 1_000
    config = RunConfig(
        env=EnvConfig(name=args.game, backend="atari", num_envs=args.envs, sticky=args.sticky,
                      atari_env=args.atari_env, episodic_life=args.episodic_life,
                      serve=args.serve, actions=action_subset(args),
                      noop_max=0 if args.protocol in NO_NOOP_PROTOCOLS else 30),
        model=model_config(args), agent=agent, seeds=args.seeds, seed=args.seed,
        total_frames=args.frames, chunk_steps=chunk,
        checkpoint_every_chunks=max(1, args.checkpoint_every // chunk),
        checkpoint_minutes=args.checkpoint_minutes,
        eval_every_frames=args.eval_every, eval_episodes=args.eval_episodes,
        eval_max_steps=args.eval_max_steps or min(27_000, max(500, steps // 4)),
        tensorboard=not args.no_tensorboard, seed_axis=args.seed_axis, buffer_note=note,
        **grid_options(argparse.Namespace(lr=args.lr or [agent.lr_start],
                                          reward_scale=args.reward_scale)),
    )
    config.check()
    return config


def dry_run(args: argparse.Namespace) -> dict:
    """Build the model for the game's action count and report its parameter counts."""
    import jax
    import jax.numpy as jnp

    from qrl.envs.atari import check_game, n_actions

    check_game(args.game)
    actions = len(action_subset(args)) or n_actions(args.game)
    try:
        net = make_q_network(model_config(args), ATARI_OBS, actions)
    except ConfigError:
        raise
    except ValueError as err:  # the builders' refusals: sizes that do not fit the game
        raise ConfigError(f"{args.variant} on {args.game}: {str(err).splitlines()[0]}") from None
    shapes = jax.eval_shape(net.init, jax.random.PRNGKey(0), jnp.zeros((1, *ATARI_OBS),
                                                                       jnp.uint8))
    counts = net.param_counts(shapes)
    layers = {"layers": args.layers} if args.arch == "reupload" else {}
    return {"variant": args.variant, "arch": args.arch, **layers, "game": args.game,
            "qubits": net.circuit.n_qubits if net.circuit else 0, "actions": actions,
            "q_values": net.n_actions, **counts}


def main(argv: list[str] | None = None) -> int:
    p = parser()
    args = p.parse_args(argv)
    if args.dry_run:
        print(json.dumps(dry_run(args)))
        return 0
    if args.resume:
        refuse_changes_on_resume(p, argv, allowed=("--resume", "--from-step"))
        out = args.resume
        config = RunConfig.load(out)
    else:
        config = config_from_args(args)
        out = args.out or Path("runs") / f"{args.variant.lower()}-{args.game}"
    note = "" if args.resume else config.buffer_note
    results = start_run(config, out, resume=bool(args.resume), note=note,
                        from_step=args.from_step)
    print(json.dumps(results))
    print(f"run folder: {out}  (plot: python -m experiments.plot {out})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    guarded(main)

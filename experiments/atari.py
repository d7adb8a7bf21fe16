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

from experiments._cli import guarded, train_or_resume
from experiments.options import Preset, agent_config, grid_options, part
from experiments.options import model_config as table_model_config
from qrl.agents.config import DDQNConfig
from qrl.errors import ConfigError
from qrl.models.qnetwork import ModelConfig, make_q_network
from qrl.models.variants import parse_variant
from qrl.train.config import EnvConfig, RunConfig

ATARI_OBS = (84, 84, 4)
PROTOCOLS = {"paper": DDQNConfig.paper, "released": DDQNConfig.released,
             "dopamine": DDQNConfig.dopamine, "freinberger": DDQNConfig.freinberger}
NO_NOOP_PROTOCOLS = ("freinberger",)  # no no-op starts (docs/model.md section 8)


PRESET = Preset("atari", defaults={
    "--variant": "D10Q", "--protocol": "paper", "--envs": 1,
    "--eval-every": 0}, helps={
    "--variant": "{D|C}{5|10|15}{D|Q}, classical, nature or classical-small",
    "--envs": "parallel games per seed",
    "--protocol": "agent hyper-parameters: the paper's, the released code's, Dopamine's DQN "
                  "(RMSProp 2.5e-4, Huber, linear epsilon), or freinberger (model.md §8's "
                  "Pong protocol: MSE, Adam, replay 100k, batch 64, no no-op starts)",
    "--lr": "learning rate; several values train side by side, vmapped with the seeds "
            "(constant-rate protocols)",
    "--eval-every": "frames between evaluations (0: only at the end)",
    "--out": "run folder (left out: runs/<variant>-<game>)"},
    protocols={name: make() for name, make in PROTOCOLS.items()})
"""Atari's options: the table's (experiments/options.py) with these defaults."""


def parser() -> argparse.ArgumentParser:
    return PRESET.parser("python -m experiments.atari", __doc__)


def model_config(args: argparse.Namespace) -> ModelConfig:
    parse_variant(args.variant)
    return table_model_config(args, PRESET)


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

    agent = agent_config(PROTOCOLS[args.protocol](), args, PRESET, args.frames)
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
        env=EnvConfig(name=args.game, backend="atari", **part(args, PRESET, "env"),
                      actions=action_subset(args),
                      noop_max=0 if args.protocol in NO_NOOP_PROTOCOLS else 30),
        model=model_config(args), agent=agent, total_frames=args.frames, chunk_steps=chunk,
        checkpoint_every_chunks=max(1, args.checkpoint_every // chunk),
        eval_max_steps=args.eval_max_steps or min(27_000, max(500, steps // 4)),
        tensorboard=not args.no_tensorboard, buffer_note=note, **part(args, PRESET, "run"),
        **grid_options(args, [agent.learning_rate]),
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

    def new_run(args: argparse.Namespace) -> tuple[RunConfig, Path, str]:
        config = config_from_args(args)
        out = args.out or Path("runs") / f"{args.variant.lower()}-{args.game}"
        return config, out, config.buffer_note

    out = train_or_resume(p, argv, new_run, args)
    print(f"run folder: {out}  (plot: python -m experiments.plot {out})", file=sys.stderr)
    return 0


if __name__ == "__main__":
    guarded(main)

"""Shared command-line plumbing: one clear error line, exit codes, config printing."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable

from qrl.agents.config import CHOICES
from qrl.errors import ConfigError
from qrl.train.control import Diverged, Interrupted

EXIT_BAD_INPUT = 2


def fail(message: str) -> None:
    """Print one line on stderr and exit 2."""
    print(f"error: {message}", file=sys.stderr)
    raise SystemExit(EXIT_BAD_INPUT)


def guarded(main: Callable[[], int | None]) -> None:
    """Run `main`, turning bad input (ConfigError) into one line and exit 2, a stop or a
    divergence into one line and its exit status; any other error keeps its traceback."""
    try:
        code = main()
    except ConfigError as err:
        fail(str(err).splitlines()[0] if str(err) else type(err).__name__)
    except Interrupted as err:
        print(f"interrupted: {err}; the checkpoint is saved, continue with --resume",
              file=sys.stderr)
        raise SystemExit(130) from None
    except Diverged as err:
        print(f"diverged: {err}; the last good checkpoint is kept (resume with --resume, "
              "e.g. after lowering the learning rate in config.json)", file=sys.stderr)
        raise SystemExit(1) from None
    raise SystemExit(code or 0)


def print_config(config) -> None:
    """The run's whole config, one JSON line on stderr."""
    print("config: " + json.dumps(config.to_dict()), file=sys.stderr)


def positive(text: str) -> int:
    """argparse type: an integer >= 1 (underscores allowed)."""
    try:
        value = int(text.replace("_", ""))
    except ValueError:
        raise ConfigError(f"expected a positive integer, got {text!r}") from None
    if value < 1:
        raise ConfigError(f"expected a positive integer, got {text!r}")
    return value


class Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit 2) instead of usage dumps."""

    def error(self, message: str) -> None:  # type: ignore[override]
        fail(f"{message} (see {self.prog} --help)")


def add_agent_flags(p: argparse.ArgumentParser, defaults) -> None:
    """Agent flags (learning rate and its decay, loss, batch, update and target periods),
    with `defaults` (a DDQNConfig) as defaults."""
    p.add_argument("--lr", type=float, nargs="+", default=[defaults.lr_start],
                   help="learning rate; several values train side by side (vmapped)")
    p.add_argument("--lr-end", type=float,
                   help="decay the learning rate linearly from --lr to this over the run")
    p.add_argument("--loss", choices=CHOICES["loss"], default=defaults.loss)
    p.add_argument("--batch-size", type=positive, default=defaults.batch_size)
    p.add_argument("--train-freq", type=positive, default=defaults.train_freq,
                   help="transitions per update")
    p.add_argument("--target-period", type=positive, default=defaults.target_period,
                   help="updates between target copies")


def add_shots_flag(p: argparse.ArgumentParser) -> None:
    """`--shots N`: every circuit readout an N-shot estimate, gradients by the parameter-shift
    rule on shots (qrl/quantum/shots.py); left out, readouts are exact."""
    p.add_argument("--shots", type=positive, default=None,
                   help="N-shot readouts and shift-rule gradients on shots (default: exact)")


def add_engine_flag(p: argparse.ArgumentParser) -> None:
    """`--engine`: the circuit simulator (qrl/quantum/engines.py); auto picks by size."""
    from qrl.quantum.engines import METHODS

    p.add_argument("--engine", default="auto", choices=METHODS,
                   help="circuit simulator: auto (default, by size and backend), heisenberg, "
                        "blocks, pairs, or host (CPU: compiled numba loops; adjoint only)")


def add_conv_flag(p: argparse.ArgumentParser) -> None:
    """`--conv`: how conv layers compute (qrl/models/patch_conv.py)."""
    from qrl.models.patch_conv import CONV_IMPLS

    p.add_argument("--conv", default="xla", choices=CONV_IMPLS,
                   help="conv layers: xla (default: XLA's convolution) or patches (the same "
                        "layer as one matrix product over image patches; much faster on a CPU "
                        "when seeds are vmapped, as in MinAtar runs)")


def agent_from_args(defaults, args: argparse.Namespace, total_frames: int):
    """`defaults` with the flags of `add_agent_flags` applied (a run of `total_frames`)."""
    import dataclasses

    agent = dataclasses.replace(defaults, lr_start=args.lr[0], train_freq=args.train_freq,
                                target_period=args.target_period, loss=args.loss,
                                batch_size=args.batch_size,
                                reward_scale=getattr(args, "reward_scale", [1.0])[0])
    if args.lr_end is not None:
        agent = dataclasses.replace(agent, lr_schedule="linear", lr_end=args.lr_end,
                                    lr_decay_frames=total_frames)
    return agent

"""Every training option, declared once: its flag, type (the entry check), default, help and
the config field it sets. The training CLIs (cartpole, minatar, atari) build their parsers,
`--help` and the config parts from this table; what differs between them is data: which
options an env takes (`Option.envs`) and its preset of defaults and help (`PRESETS`).

Adding an option: one `Option` row (tag the envs, or the algorithms, `Option.algos`, that
take it). Adding an env or an algorithm: a `Preset` and the tags of the rows it takes.
"""

from __future__ import annotations

import argparse
import dataclasses
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from experiments._cli import (
    RESUME_NOTE,
    Parser,
    description,
    nonnegative,
    nonnegative_float,
    positive,
    positive_float,
    probability,
)
from qrl.agents.config import CHOICES
from qrl.agents.ppo.config import PPOConfig
from qrl.models.patch_conv import CONV_IMPLS
from qrl.models.qnetwork import CIRCUIT_INITS
from qrl.models.reupload_encoder import ENCODER_ACTIVATIONS
from qrl.quantum import DIFF_METHODS
from qrl.quantum.circuit.architectures import ARCHITECTURES, SYMBOL_ORDERS
from qrl.quantum.engines.registry import ENGINE_NAMES
from qrl.train.config import ATARI_ENVS
from qrl.train.seed_axis import SEED_AXES

ENVS = ("cartpole", "minatar", "atari")
VECTOR, FRAMES = ("cartpole", "minatar"), ("minatar", "atari")
ALGOS = ("dqn", "ppo")
DQN, PPO = ("dqn",), ("ppo",)
ALGO_NAMES = {"dqn": "DQN", "ppo": "PPO"}
PPO_CRITICS = ("same", "mlp", "mlp-small", "minatar", "minatar-small")
PPO_DEFAULTS = PPOConfig()  # the PPO rows' defaults are its fields'
"""--critic: the actor's model with one output (same), or a classical network."""


def buffer_size(text: str) -> int | str:
    """argparse type: "auto" or a positive integer."""
    return "auto" if text == "auto" else positive(text)


def positive_or_off(text: str) -> float | None:
    """argparse type: "off" (None) or a finite number > 0."""
    return None if text == "off" else positive_float(text)


def on_off(text: str) -> bool:
    """argparse type: "on" or "off"."""
    if text not in ("on", "off"):
        raise argparse.ArgumentTypeError(f"expected on or off, got {text!r}")
    return text == "on"


@dataclass(frozen=True)
class Option:
    """One command-line option. `field` ("model.arch", "agent.batch_size", "env.num_envs",
    "run.seeds") is the config field it sets (None: the CLI reads it itself); `many` takes
    several values (a grid axis: the config takes the first, the grid all); `protocol`: its
    default comes from the preset's agent protocols (`Preset.protocols`)."""

    flag: str
    help: str | None = None
    type: Callable[[str], Any] | None = None
    default: Any = None
    choices: Sequence[str] | None = None
    switch: bool = False
    many: bool = False
    field: str | None = None
    protocol: bool = False
    envs: tuple[str, ...] = ENVS
    algos: tuple[str, ...] = DQN
    dest: str | None = None
    metavar: str | None = None
    algo_fields: tuple[tuple[str, str | None], ...] = ()  # (algo, field): another field there

    @property
    def name(self) -> str:
        """The parsed value's attribute."""
        return self.dest or self.flag.lstrip("-").replace("-", "_")

    def field_for(self, algo: str) -> str | None:
        """The config field the option sets in a run of `algo`."""
        return dict(self.algo_fields).get(algo, self.field)


LAYER_GROUPS = {"trunk": "the encoder's layers before its last Dense",
                "angles": "the encoder's last Dense (the circuit's encoding angles)",
                "circuit": "the circuit's weights (and the input/output scales without a "
                           "rate of their own)",
                "head": "the Dense layer on the readouts (a classical network: its last)",
                "input_scale": "the input scales (--input-scaling, --variant pqc)",
                "output_scale": "the output scales (--output-scaling, --variant pqc)"}
"""Layer groups with a learning rate of their own (qrl/agents/layer_groups.py)."""

LAYER_LR_OPTIONS = tuple(
    Option(f"--lr-{group.replace('_', '-')}", type=positive_float, field=f"agent.lr_{group}",
           algos=ALGOS, algo_fields=(("ppo", None),),
           help=f"learning rate of {what}; left out: "
                f"{'--lr-circuit, else --lr' if group.endswith('_scale') else '--lr'}")
    for group, what in LAYER_GROUPS.items())

OPTIONS: tuple[Option, ...] = (
    Option("--algo", default="dqn", choices=ALGOS, envs=VECTOR, algos=ALGOS,
           help="learning algorithm: dqn (the paper's Double DQN) or ppo (clipped PPO with "
                "an actor and a critic of --variant's model); --algo ppo --help lists PPO's "
                "options"),
    Option("--game", algos=ALGOS, default="breakout", envs=FRAMES),
    Option("--variant", algos=ALGOS, field="model.variant"),
    Option("--arch", algos=ALGOS, default="paper", choices=ARCHITECTURES,
           field="model.arch"),
    Option("--protocol", envs=("cartpole", "atari")),
    Option("--symbol-order", algos=ALGOS, default="circuit", choices=SYMBOL_ORDERS,
           field="model.symbol_order",
           help="tfq_sorted: the released code's string-sorted symbol binding"),
    Option("--seeds", algos=ALGOS, type=positive, default=5, field="run.seeds"),
    Option("--seed", algos=ALGOS, type=nonnegative, default=0, field="run.seed",
           help="base seed"),
    Option("--steps", algos=ALGOS, type=positive, envs=VECTOR),
    Option("--frames", type=positive, default=10_000_000, envs=("atari",),
           help="emulator frames/seed"),
    Option("--envs", algos=ALGOS, type=positive, field="env.num_envs"),
    Option("--env", default="jax", choices=("jax", "gymnasium"), field="env.backend",
           envs=("cartpole",)),
    Option("--sticky", type=probability, default=0.0, field="env.sticky", envs=("atari",),
           help="repeat-action probability"),
    Option("--episodic-life", switch=True, field="env.episodic_life", envs=("atari",),
           help="a lost life ends the TD target's bootstrap (Nature DQN); returns and "
                "episodes still count whole games"),
    Option("--serve", switch=True, field="env.serve", envs=("atari",),
           help="press FIRE right after a lost life (Breakout's serve; OpenAI baselines' "
                "FireResetEnv); the replay stores the executed action"),
    Option("--atari-env", default="vector", choices=ATARI_ENVS, field="env.atari_env",
           envs=("atari",),
           help="vector: ale-py's C++ env (fastest); python: one emulator per game, "
                "checkpointed, so --resume continues the games exactly"),
    Option("--actions", default="all", choices=("all", "reduced"), envs=("atari",),
           help="reduced: the agent picks among NOOP, RIGHT, LEFT (Pong, docs/model.md §8)"),
    Option("--diff", algos=ALGOS, choices=DIFF_METHODS,
           help="circuit gradient; left out: adjoint, or parameter_shift with --shots (the "
                "only rule that works on sampled readouts)"),
    Option("--qubits", algos=ALGOS, type=positive, field="model.qubits",
           help="override the variant's qubit count"),
    Option("--reupload", algos=ALGOS, switch=True, field="model.reupload",
           envs=("cartpole", "atari"),
           help="data re-uploading"),
    Option("--identity-init", switch=True, field="model.identity_init", envs=("atari",),
           help="identity-block init"),
    Option("--output-scaling", algos=ALGOS, switch=True, field="model.output_scaling",
           help="trainable <Z> scaling"),
    Option("--layers", algos=ALGOS, type=positive, default=5, field="model.layers",
           help="re-uploading layers L, 1 to 1,000 (deeper circuits do not fit in memory to "
                "build; --arch reupload; default %(default)s)"),
    Option("--init", algos=ALGOS, default="auto", choices=CIRCUIT_INITS,
           field="model.init",
           help="circuit weights: uniform(0, 2pi) or near-identity N(0, (0.01 pi)^2); auto "
                "(default): near-identity for --arch reupload, else uniform"),
    Option("--encoder-activation", algos=ALGOS, default="linear",
           choices=ENCODER_ACTIVATIONS,
           field="model.encoder_activation",
           help="the encoder's last activation (--arch reupload)"),
    Option("--input-scaling", algos=ALGOS, switch=True, field="model.input_scaling",
           help="a trainable scale per encoding angle, initialised 1"),
    Option("--reward-scale", type=positive_float, many=True, default=[1.0],
           field="agent.reward_scale",
           help="rewards times c before the TD target; several values train side by side, "
                "vmapped with the seeds"),
    Option("--lr", type=positive_float, many=True, field="agent.learning_rate",
           protocol=True, dest="learning_rate", metavar="LR", algos=ALGOS,
           algo_fields=(("ppo", "agent.lr"),),
           help="learning rate; several values train side by side (vmapped)"),
    Option("--lr-end", type=positive_float, envs=VECTOR,
           help="decay the learning rate linearly from --lr to this over the run"),
    Option("--loss", choices=CHOICES["loss"], field="agent.loss", protocol=True, envs=VECTOR,
           help="TD loss"),
    Option("--batch-size", type=positive, field="agent.batch_size", protocol=True,
           envs=VECTOR, help="transitions sampled per update"),
    Option("--train-freq", type=positive, field="agent.train_freq", protocol=True,
           envs=VECTOR, help="transitions per update (at most 2**31-1)"),
    Option("--target-period", type=positive, field="agent.target_period", protocol=True,
           envs=VECTOR, help="updates between target copies (at most 2**31-1)"),
    *LAYER_LR_OPTIONS,
    Option("--buffer-size", type=positive, field="agent.buffer_size", protocol=True,
           envs=("minatar",),
           help="replay capacity in transitions per seed; one of at least --steps never "
                "overwrites, so it trains the same"),
    Option("--epsilon-steps", type=positive, field="agent.epsilon_duration", protocol=True,
           envs=("minatar",), help="env steps of the linear epsilon decay 1 -> 0.05"),
    Option("--buffer", type=buffer_size, default="auto", envs=("atari",),
           help="replay capacity (frames) per seed, or auto (default): the paper's 1,000,000 "
                "(at most the run's length) where it fits in memory, else the largest size "
                "that fits"),
    Option("--learning-starts", type=positive, envs=("atari",),
           help="transitions before learning"),
    Option("--num-steps", type=positive, default=PPO_DEFAULTS.num_steps, field="agent.num_steps",
           envs=VECTOR, algos=PPO, help="vector steps per rollout (each of the --envs envs "
                                        "steps this many times, then the update)"),
    Option("--update-epochs", type=positive, default=PPO_DEFAULTS.update_epochs,
           field="agent.update_epochs",
           envs=VECTOR, algos=PPO, help="passes over each rollout"),
    Option("--minibatches", type=positive, default=PPO_DEFAULTS.num_minibatches,
           field="agent.num_minibatches",
           envs=VECTOR, algos=PPO, help="minibatches per pass (divides --envs x --num-steps)"),
    Option("--gae-lambda", type=probability, default=PPO_DEFAULTS.gae_lambda,
           field="agent.gae_lambda",
           envs=VECTOR, algos=PPO, help="GAE's lambda"),
    Option("--clip-eps", type=positive_float, default=PPO_DEFAULTS.clip_eps,
           field="agent.clip_eps",
           envs=VECTOR, algos=PPO, help="the policy ratio's clip range"),
    Option("--value-clip", type=positive_or_off, default=PPO_DEFAULTS.clip_value,
           field="agent.clip_value",
           envs=VECTOR, algos=PPO, help="the value loss's clip range, or off"),
    Option("--vf-coef", type=nonnegative_float, default=PPO_DEFAULTS.vf_coef,
           field="agent.vf_coef",
           envs=VECTOR, algos=PPO, help="the value loss's weight"),
    Option("--ent-coef", type=nonnegative_float, default=PPO_DEFAULTS.ent_coef,
           field="agent.ent_coef",
           envs=VECTOR, algos=PPO, help="the entropy bonus's weight"),
    Option("--max-grad-norm", type=positive_or_off, default=PPO_DEFAULTS.max_grad_norm,
           field="agent.max_grad_norm",
           envs=VECTOR, algos=PPO, help="clip the gradient's global norm to this, or off"),
    Option("--anneal-lr", type=on_off, default="on" if PPO_DEFAULTS.anneal_lr else "off",
           field="agent.anneal_lr", envs=VECTOR,
           algos=PPO, metavar="{on,off}", help="anneal the learning rate linearly to 0"),
    Option("--critic", default="same", choices=PPO_CRITICS, field="agent.critic",
           envs=VECTOR, algos=PPO,
           help="the critic: --variant's model with one output (same: a circuit critic for "
                "the circuit variants), or a classical network"),
    Option("--inverse-temperature", switch=True, field="agent.inverse_temperature",
           envs=VECTOR, algos=PPO,
           help="a trainable inverse temperature on the actor's logits (Jerbi et al.)"),
    Option("--shots", type=positive, field="model.shots",
           help="N-shot readouts and shift-rule gradients on shots (N at most 2**31-1); left "
                "out: exact"),
    Option("--engine", algos=ALGOS, default="auto", choices=ENGINE_NAMES,
           field="model.engine",
           help="circuit simulator: auto (by size and backend), heisenberg, blocks, pairs, "
                "or host (CPU: compiled numba loops; adjoint only)"),
    Option("--conv", algos=ALGOS, default="auto", choices=CONV_IMPLS, field="model.conv",
           envs=FRAMES,
           help="conv layers: auto (default: patches on the CPU, xla elsewhere), xla (XLA's "
                "convolution) or patches (the same layer as one matrix product over image "
                "patches; much faster on a CPU when seeds are vmapped)"),
    Option("--eval-every", algos=ALGOS, type=nonnegative, default=10_000,
           field="run.eval_every_frames",
           help="env steps between evaluations (0: only at the end)"),
    Option("--eval-episodes", type=positive, default=5, field="run.eval_episodes",
           envs=("atari",)),
    Option("--eval-max-steps", type=positive, envs=("atari",),
           help="agent steps per evaluation episode (left out: min(27000, run/4))"),
    Option("--seed-axis", default="auto", choices=SEED_AXES, field="run.seed_axis",
           envs=("atari",),
           help="run the seeds' updates batched (vmap) or one by one (map: in a loop, "
                "unroll: unrolled); auto: on a CPU map for 14+ qubits, unroll for conv "
                "networks, else vmap"),
    Option("--checkpoint-every", type=positive, default=10_000, envs=("atari",),
           help="agent steps between checkpoints"),
    Option("--checkpoint-minutes", type=nonnegative_float, default=15.0,
           field="run.checkpoint_minutes", envs=("atari",),
           help="also checkpoint after this many minutes of wall time (0: off)"),
    Option("--chunk", algos=ALGOS, type=positive, default=1_000, field="run.chunk_steps",
           envs=VECTOR,
           help="steps per jitted chunk"),
    Option("--out", algos=ALGOS, type=Path, help="run folder"),
    Option("--resume", algos=ALGOS, type=Path, help="continue the run in this folder"),
    Option("--from-step", algos=ALGOS, type=nonnegative,
           help="with --resume: continue from this checkpoint step (a damaged newest "
                "checkpoint's error names the previous one); newer steps are deleted"),
    Option("--dry-run", switch=True, envs=("atari",),
           help="build the model, print its sizes"),
    Option("--no-tensorboard", algos=ALGOS, switch=True, help="no TensorBoard event files"),
)
"""Every training option, in --help's order."""

BY_FLAG = {o.flag: o for o in OPTIONS}


@dataclass(frozen=True)
class Preset:
    """What one training CLI takes: its env (the `Option.envs` tag), algorithm, defaults
    and help texts by flag, and `protocols` ({name: DDQNConfig}, the first the default):
    a `protocol` option defaults to their common value, or to None (filled in from the
    chosen protocol by `protocol_args`) where they differ."""

    env: str
    algo: str = "dqn"
    defaults: Mapping[str, Any] = field(default_factory=dict)
    helps: Mapping[str, str] = field(default_factory=dict)
    protocols: Mapping[str, Any] = field(default_factory=dict)

    def options(self) -> tuple[Option, ...]:
        """The options this CLI takes, in --help's order."""
        return tuple(o for o in OPTIONS if self.env in o.envs and self.algo in o.algos)

    def argument(self, o: Option) -> tuple[tuple[str, ...], dict[str, Any]]:
        """add_argument's arguments of option `o` under this preset."""
        default = self.defaults.get(o.flag, o.default)
        help = self.helps.get(o.flag, o.help)
        if o.protocol and self.protocols and o.flag not in self.defaults:
            name = o.field.split(".", 1)[1]
            values = {p: getattr(agent, name) for p, agent in self.protocols.items()}
            if len(set(values.values())) == 1:
                default = next(iter(values.values()))
            else:
                default = None
                each = "; ".join(f"--protocol {p}: {v}" for p, v in values.items())
                help = f"{help} (default: {each})"
        if o.many and default is not None and not isinstance(default, list):
            default = [default]
        kwargs: dict[str, Any] = {"help": help, "default": default}
        if o.switch:
            kwargs.update(action="store_true", default=False)
        else:
            kwargs.update(type=o.type, choices=o.choices)
            if o.many:
                kwargs["nargs"] = "+"
        if o.dest:
            kwargs["dest"] = o.dest
        if o.metavar:
            kwargs["metavar"] = o.metavar
        if o.flag == "--protocol":
            kwargs["choices"] = list(self.protocols)
        return (o.flag,), {k: v for k, v in kwargs.items() if v is not None or k == "default"}

    def parser(self, prog: str, doc: str | None) -> argparse.ArgumentParser:
        """The CLI's parser: every option of this preset, from the table."""
        p = Parser(prog=prog, description=description(doc), epilog=RESUME_NOTE)
        for o in self.options():
            flags, kwargs = self.argument(o)
            p.add_argument(*flags, **kwargs)
        return p


def first(value: Any) -> Any:
    """A `many` option's config value: its first (a grid's values go to `grid_options`)."""
    return value[0] if isinstance(value, list) else value


def part(args: argparse.Namespace, preset: Preset, name: str) -> dict[str, Any]:
    """The config fields of part `name` ("model", "agent", "env", "run") that this preset's
    options set, from the parsed `args`."""
    out = {}
    for o in preset.options():
        where = o.field_for(preset.algo)
        if where and where.split(".", 1)[0] == name:
            out[where.split(".", 1)[1]] = first(getattr(args, o.name))
    return out


def diff_from_args(args: argparse.Namespace) -> str:
    """--diff as given, else adjoint (exact readouts) or parameter_shift (with --shots)."""
    if args.diff is not None:
        return args.diff
    return "parameter_shift" if getattr(args, "shots", None) else "adjoint"


def model_config(args: argparse.Namespace, preset: Preset, **changes: Any):
    """The ModelConfig of the parsed flags (`changes` replace fields)."""
    from qrl.models.qnetwork import ModelConfig

    return ModelConfig(**{**part(args, preset, "model"), "diff": diff_from_args(args),
                          **changes})


def protocol_args(args: argparse.Namespace, preset: Preset, agent: Any) -> argparse.Namespace:
    """`args` with the agent options left out (None) taken from `agent` (a DDQNConfig): the
    chosen protocol's values, which a flag given beside --protocol overrides."""
    filled = dict(vars(args))
    for o in preset.options():
        if o.field_for(preset.algo) and o.field_for(preset.algo).startswith("agent.") \
                and filled.get(o.name) is None:
            value = getattr(agent, o.field.split(".", 1)[1])
            filled[o.name] = [value] if o.many else value
    return argparse.Namespace(**filled)


def agent_config(defaults: Any, args: argparse.Namespace, preset: Preset,
                 total_frames: int) -> Any:
    """`defaults` (a DDQNConfig) with the agent options applied (a run of `total_frames`);
    an option left out (None) keeps the default's value."""
    given = {k: v for k, v in part(args, preset, "agent").items() if v is not None}
    agent = dataclasses.replace(defaults, **given)
    if getattr(args, "lr_end", None) is not None:
        agent = dataclasses.replace(agent, lr_schedule="linear", lr_end=args.lr_end,
                                    lr_decay_frames=total_frames)
    return agent


def grid_options(args: argparse.Namespace, learning_rates: Sequence[float] | None = None
                 ) -> dict[str, Any]:
    """RunConfig grid fields: an option given several values becomes an axis of the run
    (`learning_rates`: the rates when --lr was left out)."""
    lrs = tuple(args.learning_rate or learning_rates or ())
    scales = tuple(getattr(args, "reward_scale", None) or ())  # PPO takes none
    return {"grid_learning_rate": lrs if len(lrs) > 1 else (),
            "grid_reward_scale": scales if len(scales) > 1 else ()}



def ppo_agent_config(defaults: Any, args: argparse.Namespace, preset: Preset) -> Any:
    """`defaults` (a PPOConfig) with the PPO options applied: --critic same is the actor's
    model (None), --value-clip/--max-grad-norm off are None, --lr-<group> rates go to
    group_lrs; an --lr left out keeps the default's."""
    given = part(args, preset, "agent")
    if given.get("lr") is None:
        given.pop("lr", None)
    if given.get("critic") == "same":
        given["critic"] = None
    groups = tuple((g, getattr(args, f"lr_{g}")) for g in LAYER_GROUPS
                   if getattr(args, f"lr_{g}", None) is not None)
    return dataclasses.replace(defaults, **given, group_lrs=groups or defaults.group_lrs)


def algo_of(argv: Sequence[str] | None, prog: str | None = None) -> str:
    """The --algo of a command line (None: sys.argv[1:]); dqn if left out."""
    import sys

    p = Parser(prog=prog, add_help=False)
    p.add_argument("--algo", default="dqn", choices=ALGOS)
    return p.parse_known_args(sys.argv[1:] if argv is None else list(argv))[0].algo


def algo_parser(presets: Mapping[str, Preset], prog: str, doc: str | None,
                argv: Sequence[str] | None) -> tuple[argparse.ArgumentParser, Preset]:
    """The parser and preset of the command line's --algo; a flag only another algorithm
    takes is refused (one line)."""
    from experiments._cli import given_flags
    from qrl.errors import ConfigError

    algo = algo_of(argv, prog)
    preset = presets[algo]
    mine = {o.flag for o in preset.options()}
    for other, theirs in presets.items():
        if other == algo:
            continue
        wrong = [f for f in given_flags(theirs.parser(prog, doc), argv)
                 if f not in mine and f != "--help"]
        if wrong:
            verb, it = ("is", "it") if len(wrong) == 1 else ("are", "them")
            raise ConfigError(f"{', '.join(wrong)} {verb} {ALGO_NAMES[other]}'s (--algo "
                              f"{other}); --algo {algo} does not take {it}: drop {it}")
    return preset.parser(prog, doc), preset

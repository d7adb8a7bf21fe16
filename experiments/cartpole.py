"""Train a hybrid (or classical) DDQN agent on CartPole-v1, the paper's Fig. "Hybrid D5D on
CartPole": `python -m experiments.cartpole --variant D5D --seeds 5`.

The whole loop is jitted (gymnax CartPole inside `lax.scan`, vmapped over seeds);
`--env gymnasium` runs gymnasium's CartPole on the host instead.

`--variant pqc --layers 5` is the pure quantum Q-network (docs/model.md section 9: the
observation straight into a 4-qubit circuit); `--protocol cleanqrl` trains it as CleanQRL's
CartPole benchmark does (1 env, 200k steps, plain DQN, an Adam rate per parameter group).

`--algo ppo` trains a policy instead (clipped PPO, PureJaxRL's CartPole settings: 4 envs,
rollouts of 128 steps, 500k steps; docs/model.md section 10): `--variant pqc` is the circuit
actor (logits = output scale x <Z_a>) and circuit critic, `--critic mlp` a classical critic;
`--algo ppo --help` lists its options.
"""

from __future__ import annotations

import argparse
import dataclasses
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
    protocol_args,
)
from qrl.agents.config import DDQNConfig
from qrl.agents.ppo.config import PPOConfig
from qrl.errors import ConfigError
from qrl.models.classical import VECTOR_NETWORKS
from qrl.models.pqc import PQC
from qrl.models.qnetwork import ModelConfig
from qrl.models.variants import parse_variant
from qrl.train.config import EnvConfig, RunConfig

# Settings that learn CartPole within 100k steps (the paper gives none for CartPole): 4 envs
# per seed and one update per 4 transitions (one per vector step).
CARTPOLE_AGENT = DDQNConfig(
    gamma=0.99, batch_size=32, buffer_size=50_000, target="double", loss="mse",
    learning_rate=1e-3, lr_schedule="constant", target_update="hard", target_period=125,
    train_freq=4, learning_starts=1_000, epsilon_schedule="linear", epsilon_start=1.0,
    epsilon_end=0.01, epsilon_duration=10_000, eval_epsilon=0.001, frame_skip=1,
)
CARTPOLE_STEPS = 100_000
CARTPOLE_OBS = 4  # numbers per observation: the pqc model's default qubit count
CARTPOLE_ENVS = 4  # with --env jax; 1 with --env gymnasium

# CleanQRL's CartPole benchmark for its quantum DQN (configs/benchmarks/
# dqn_quantum_cartpole.yaml, cleanqrl/dqn_quantum.py; docs/model.md section 9). Its
# learning_starts 1000 is tested as "0-based step > 1000", i.e. from the 1,002nd stored
# transition; its target copy (tau 1.0) every env step from then on makes the target equal
# the online network at every update: a hard copy after every update. epsilon_duration is
# its exploration_fraction (0.5) times the run's steps (CLEANQRL_EXPLORATION).
CLEANQRL_AGENT = DDQNConfig(
    gamma=0.99, batch_size=16, buffer_size=10_000, target="dqn", loss="mse",
    optimizer="adam", learning_rate=1e-3, lr_schedule="constant", lr_input_scale=1e-3,
    lr_output_scale=0.1, target_update="hard", target_period=1, train_freq=3,
    learning_starts=1_002, epsilon_schedule="linear", epsilon_start=1.0, epsilon_end=0.01,
    epsilon_duration=100_000, eval_epsilon=0.001, frame_skip=1,
)
CLEANQRL_STEPS = 200_000
CLEANQRL_ENVS = 1
CLEANQRL_EXPLORATION = 0.5
PROTOCOLS = {"qrl": CARTPOLE_AGENT, "cleanqrl": CLEANQRL_AGENT}


PRESET = Preset("cartpole", protocols=PROTOCOLS, defaults={
    "--variant": "D5D", "--protocol": "qrl", "--out": Path("runs/cartpole")}, helps={
    "--variant": "hybrid {D|C}<qubits>{D|Q}, pqc (the pure quantum Q-network, --arch pqc), "
                 "mlp, or mlp-small (the hybrids' trunk)",
    "--arch": "circuit of a hybrid variant; --variant pqc reads the default as pqc",
    "--protocol": "agent settings: qrl's (4 envs, Double DQN, 100k steps) or cleanqrl "
                  "(CleanQRL's benchmark for --variant pqc: 1 env, DQN, batch 16, replay 10k, "
                  "an update per 3 steps, target copied every update, Adam 1e-3 with 0.1 on "
                  "the output scales, epsilon 1 -> 0.01 over half the steps, 200k steps); a "
                  "flag given beside it overrides its value",
    "--steps": f"env steps per seed; --protocol cleanqrl: {CLEANQRL_STEPS} "
               f"(default: {CARTPOLE_STEPS})",
    "--envs": "parallel envs per seed (left out: 4, or 1 with --env gymnasium or --protocol "
              "cleanqrl)",
    "--env": None,
    "--qubits": "override the variant's qubit count (pqc: at least the observation's 4, the "
                "default)",
    "--reupload": "data re-uploading (--arch paper)"})
"""CartPole's options: the table's (experiments/options.py) with these defaults."""


CARTPOLE_PPO = PPOConfig()  # PureJaxRL's CartPole-v1 config (its ppo.py)
CARTPOLE_PPO_STEPS = CARTPOLE_PPO.total_timesteps

PPO_PRESET = Preset("cartpole", algo="ppo", defaults={
    "--variant": "mlp", "--out": Path("runs/cartpole"), "--steps": CARTPOLE_PPO_STEPS,
    "--envs": CARTPOLE_PPO.num_envs, "--lr": CARTPOLE_PPO.lr}, helps={
    "--variant": "the actor's (and critic's) model: pqc (the circuit actor and critic, "
                 "docs/model.md section 10), mlp, mlp-small, or a hybrid {D|C}<qubits>D",
    "--arch": "circuit of a hybrid variant; --variant pqc reads the default as pqc",
    "--steps": "env steps per seed (all envs)", "--envs": "parallel envs per seed",
    "--qubits": PRESET.helps["--qubits"], "--reupload": PRESET.helps["--reupload"],
    "--lr": "Adam's learning rate; several values train side by side (vmapped)"})
"""CartPole's options under --algo ppo."""

PRESETS = {"dqn": PRESET, "ppo": PPO_PRESET}
PROG = "python -m experiments.cartpole"


def parser(algo: str = "dqn") -> argparse.ArgumentParser:
    return PRESETS[algo].parser(PROG, __doc__)


def protocol_agent(args: argparse.Namespace) -> tuple[DDQNConfig, int, int]:
    """(agent, steps, envs per seed) of --protocol with the flags given beside it."""
    if args.protocol == "cleanqrl":
        steps = args.steps or CLEANQRL_STEPS
        agent = dataclasses.replace(CLEANQRL_AGENT,
                                    epsilon_duration=max(1, round(CLEANQRL_EXPLORATION * steps)))
        return agent, steps, args.envs or CLEANQRL_ENVS
    envs = args.envs or (CARTPOLE_ENVS if args.env == "jax" else 1)
    return CARTPOLE_AGENT, args.steps or CARTPOLE_STEPS, envs


def model_from_args(args: argparse.Namespace) -> ModelConfig:
    """The ModelConfig; --variant pqc runs --arch pqc on 4 qubits (one per observation
    number) with its input and output scaling always on, and config.json says so."""
    preset = PRESETS[getattr(args, "algo", "dqn")]
    pqc = parse_variant(args.variant).pqc
    arch = PQC if pqc and args.arch == "paper" else args.arch
    return model_config(args, preset, arch=arch, qubits=args.qubits or (
        CARTPOLE_OBS if pqc else None), output_scaling=args.output_scaling or pqc,
        input_scaling=args.input_scaling or pqc)


def ppo_config_from_args(args: argparse.Namespace) -> RunConfig:
    """A PPO run's config from the parsed --algo ppo flags (checked)."""
    config = RunConfig(
        env=EnvConfig(name="CartPole-v1", **part(args, PPO_PRESET, "env")),
        model=model_from_args(args), agent=ppo_agent_config(CARTPOLE_PPO, args, PPO_PRESET),
        algo="ppo", total_frames=args.steps, eval_episodes=10, eval_max_steps=500,
        checkpoint_every_chunks=10, tensorboard=not args.no_tensorboard,
        **part(args, PPO_PRESET, "run"), **grid_options(args))
    config.check()
    return config


def config_from_args(args: argparse.Namespace) -> RunConfig:
    variant = parse_variant(args.variant)
    if not variant.has_circuit and variant.name not in VECTOR_NETWORKS:
        raise ConfigError(f"CartPole takes hybrid variants, 'mlp' or 'mlp-small' (classical), "
                          f"or 'pqc', not {variant.name!r}")
    if getattr(args, "algo", "dqn") == "ppo":
        return ppo_config_from_args(args)
    if args.protocol == "cleanqrl" and not variant.pqc:
        raise ConfigError(f"--protocol cleanqrl is CleanQRL's benchmark of its quantum DQN "
                          f"(--variant pqc), not of {variant.name}; use --variant pqc or "
                          "--protocol qrl")
    defaults, steps, envs = protocol_agent(args)
    args = protocol_args(args, PRESET, defaults)
    config = RunConfig(
        env=EnvConfig(name="CartPole-v1", **{**part(args, PRESET, "env"), "num_envs": envs}),
        model=model_from_args(args), agent=agent_config(defaults, args, PRESET, steps),
        total_frames=steps, eval_episodes=10, eval_max_steps=500, checkpoint_every_chunks=10,
        tensorboard=not args.no_tensorboard, **part(args, PRESET, "run"), **grid_options(args),
    )
    config.check()
    return config


def main(argv: list[str] | None = None) -> int:
    p, _ = algo_parser(PRESETS, PROG, __doc__, argv)
    train_or_resume(p, argv, lambda args: (config_from_args(args), args.out, ""))
    return 0


if __name__ == "__main__":
    guarded(main)

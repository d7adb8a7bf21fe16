"""PPO's hyper-parameters: defaults are PureJaxRL's CartPole-v1 config (its ppo.py)."""

from __future__ import annotations

from dataclasses import dataclass

from qrl.errors import ConfigError


@dataclass(frozen=True)
class PPOConfig:
    """One PPO learner (one seed): rollouts of num_envs x num_steps, then update_epochs passes
    of num_minibatches minibatches each."""

    num_envs: int = 4
    num_steps: int = 128              # vector steps per rollout
    total_timesteps: int = 500_000    # env steps of the run (all envs)
    update_epochs: int = 4
    num_minibatches: int = 4
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_eps: float = 0.2             # the policy ratio's clip range
    clip_value: float | None = 0.2    # the value clip range (None: unclipped value loss)
    vf_coef: float = 0.5
    ent_coef: float = 0.01
    max_grad_norm: float | None = 0.5
    lr: float = 2.5e-4                # Adam's rate (annealed linearly to 0 when anneal_lr)
    anneal_lr: bool = True
    adam_eps: float = 1e-5
    normalize_advantages: bool = True  # per minibatch
    bootstrap_truncated: bool = True  # a step-limit end adds gamma V(last obs) to its reward
    # (PureJaxRL treats it as terminal; False does that)
    group_lrs: tuple[tuple[str, float], ...] = ()  # (layer group, rate) pairs, as DQN's
    # lr_<group> (qrl/agents/layer_groups.py), e.g. CleanQRL's (("input_scale", 1e-3),
    # ("circuit", 1e-3), ("output_scale", 0.1)); the others follow lr; all are annealed
    critic: str | None = None         # the critic's own network (a classical variant such as
    # "mlp"); None: the actor's model with one output (make_train's critic_variant)
    inverse_temperature: bool = False  # Jerbi's trainable beta on the logits (make_train's)

    def __post_init__(self) -> None:
        from qrl.agents.layer_groups import GROUPS

        for group, rate in self.group_lrs:
            if group not in GROUPS or not rate > 0:
                raise ConfigError(f"ppo group_lrs: ({group!r}, {rate}) is not a layer group "
                                  f"and a positive rate; groups: {', '.join(GROUPS)}")
        for name in ("num_envs", "num_steps", "total_timesteps", "update_epochs",
                     "num_minibatches"):
            value = getattr(self, name)
            if isinstance(value, bool) or not isinstance(value, int) or value < 1:
                raise ConfigError(f"ppo {name} must be a positive integer, got {value!r}")
        if self.batch_size % self.num_minibatches:
            raise ConfigError(f"ppo num_minibatches {self.num_minibatches} must divide the "
                              f"rollout's num_envs x num_steps = {self.batch_size}")
        if self.num_updates < 1:
            raise ConfigError(f"ppo total_timesteps {self.total_timesteps} is less than one "
                              f"rollout ({self.batch_size} env steps)")
        for name in ("gamma", "gae_lambda"):
            if not 0.0 <= getattr(self, name) <= 1.0:
                raise ConfigError(f"ppo {name} must lie in [0, 1], got {getattr(self, name)}")
        for name in ("clip_eps", "lr", "adam_eps"):
            if not getattr(self, name) > 0:
                raise ConfigError(f"ppo {name} must be positive, got {getattr(self, name)}")
        for name in ("clip_value", "max_grad_norm"):
            if getattr(self, name) is not None and not getattr(self, name) > 0:
                raise ConfigError(f"ppo {name} must be positive or None, got "
                                  f"{getattr(self, name)}")

    @property
    def batch_size(self) -> int:
        """Transitions per rollout."""
        return self.num_envs * self.num_steps

    @property
    def minibatch_size(self) -> int:
        return self.batch_size // self.num_minibatches

    @property
    def num_updates(self) -> int:
        """Rollout + update rounds of the run (total_timesteps // batch_size, as PureJaxRL)."""
        return self.total_timesteps // self.batch_size

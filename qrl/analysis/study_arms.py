"""The studies' arms: one command per arm, every arm of a study at the same budget.

"what-makes-it-learn" (docs/results/what-makes-it-learn.md): CartPole arms train 5 seeds x
100k steps at three learning rates side by side (15 (lr, seed) pairs in one process: 1e-3,
3e-4, 1e-4, and 3e-3, 1e-2, 3e-2 for the "-hi" arms); MinAtar arms 3 seeds x 200k steps at
the default rate (1e-3).

"answers-that-hold" (docs/results/answers-that-hold.md): each CartPole arm is one model at
one rate, 100 seeds x 200k steps, run as four processes (parts) of 25 seeds with seed bases
0, 25, 50, 75, so several `run` processes share an arm; MinAtar arms 5 seeds x 200k steps at
`--lr 1e-3 3e-3` side by side.

"policies" (docs/results/policies.md): the same models trained as policies (PPO), 25 seeds x
200k env steps per CartPole arm and the answers-that-hold MinAtar Breakout budget, each set
against its answers-that-hold DDQN arm (`Study.pairs`).
"""

from __future__ import annotations

from dataclasses import dataclass

CARTPOLE_LRS = ("1e-3", "3e-4", "1e-4")
HIGH_LRS = ("3e-3", "1e-2", "3e-2")  # a second grid: every arm learned fastest at 1e-3
MINATAR_STEPS = 200_000
MINATAR_BUDGET = ("--seeds", "3", "--steps", str(MINATAR_STEPS), "--no-tensorboard")
MINATAR_GAMES = ("breakout", "space_invaders", "freeway")


@dataclass(frozen=True)
class Arm:
    """One arm: its run folder's name, what it tests, and its command's flags."""

    name: str
    env: str                 # "cartpole" or "minatar"
    label: str
    flags: tuple[str, ...]   # the arm's own flags (the budget is added by `argv`)
    game: str | None = None  # MinAtar game
    size: str = "hybrid"     # "hybrid", "classical-small" (the hybrid's size), "classical"
    lrs: tuple[str, ...] = CARTPOLE_LRS  # CartPole's learning-rate grid
    budget: tuple[str, ...] = ()  # seeds, steps and rates; () for what-makes-it-learn's
    group: str = ""          # the arm this one is a part of (its seeds); "" for itself

    @property
    def module(self) -> str:
        return f"experiments.{self.env}"

    def argv(self) -> tuple[str, ...]:
        """The arm's full command line after `python -m <module>` (no --out)."""
        game = ("--game", self.game) if self.game else ()
        budget = self.budget or MINATAR_BUDGET
        if self.env == "cartpole" and not self.budget:
            budget = ("--seeds", "5", "--lr", *self.lrs, "--no-tensorboard")
        return (*game, *self.flags, *budget)

    def command(self) -> str:
        return " ".join(("python -m", self.module, *self.argv()))

    @property
    def key(self) -> str:
        """The arm a report shows this one under (its group, else its name)."""
        return self.group or self.name


def _cartpole(name: str, label: str, *flags: str, size: str = "hybrid",
              lrs: tuple[str, ...] = CARTPOLE_LRS) -> Arm:
    return Arm(name, "cartpole", label, flags, size=size, lrs=lrs)


REUP = ("--arch", "reupload", "--layers", "5")
CARTPOLE_ARMS = (
    _cartpole("d5d", "D5D as it is (Dense head)", "--variant", "D5D"),
    _cartpole("d5q", "D5Q as it is (<Z> readouts)", "--variant", "D5Q"),
    _cartpole("d5d-reupload", "D5D + re-uploading", "--variant", "D5D", "--reupload"),
    _cartpole("d5q-outscale", "D5Q + output scaling", "--variant", "D5Q", "--output-scaling"),
    _cartpole("d5d-inscale", "D5D + input scaling", "--variant", "D5D", "--input-scaling"),
    _cartpole("d5d-all", "D5D + re-uploading + input scaling", "--variant", "D5D",
              "--reupload", "--input-scaling"),
    _cartpole("reup4", "re-uploading hybrid, 4 qubits x 5 layers", *REUP, "--variant", "D4D"),
    _cartpole("reup4-uniform", "re-uploading hybrid, 4 x 5, uniform init", *REUP,
              "--variant", "D4D", "--init", "uniform"),
    _cartpole("reup4-inscale", "re-uploading hybrid, 4 x 5, + input scaling", *REUP,
              "--variant", "D4D", "--input-scaling"),
    _cartpole("reup5", "re-uploading hybrid, 5 qubits x 5 layers", *REUP, "--variant", "D5D"),
    _cartpole("mlp-small", "classical mlp-small (the hybrids' trunk, 386 parameters)",
              "--variant", "mlp-small", size="classical-small"),
    _cartpole("mlp", "classical mlp (64, 64)", "--variant", "mlp", size="classical"),
    _cartpole("d5d-hi", "D5D as it is, larger rates", "--variant", "D5D", lrs=HIGH_LRS),
    _cartpole("d5d-inscale-hi", "D5D + input scaling, larger rates", "--variant", "D5D",
              "--input-scaling", lrs=HIGH_LRS),
    _cartpole("reup5-hi", "re-uploading hybrid, 5 x 5, larger rates", *REUP, "--variant",
              "D5D", lrs=HIGH_LRS),
)

_MINATAR_VARIANTS = (
    ("C5Q", "C5Q (paper circuit, <Z> readouts)", ("--variant", "C5Q"), "hybrid"),
    ("C5D", "C5D (paper circuit, Dense head)", ("--variant", "C5D"), "hybrid"),
    ("reupload", "re-uploading hybrid C5D, 5 x 5", (*REUP, "--variant", "C5D"), "hybrid"),
    ("minatar-small", "minatar-small (the hybrids' trunk)", ("--variant", "minatar-small"),
     "classical-small"),
    ("minatar", "minatar (Young & Tian's network)", ("--variant", "minatar"), "classical"),
)
MINATAR_ARMS = tuple(
    Arm(f"mn-{game}-{key}", "minatar", label, flags, game=game, size=size)
    for game in MINATAR_GAMES for key, label, flags, size in _MINATAR_VARIANTS
)
ARMS = CARTPOLE_ARMS + MINATAR_ARMS


PARTS = 4
HOLD_SEEDS = 100  # per CartPole arm, in PARTS processes
HOLD_STEPS = 200_000
HOLD_EVAL = ("--eval-every", "10000")
HOLD_MINATAR_LRS = ("1e-3", "3e-3")
HOLD_MINATAR_SEEDS = 5


def _hold_cartpole(name: str, label: str, lr: str | None, *flags: str,
                   size: str = "hybrid", seeds: int = HOLD_SEEDS) -> tuple[Arm, ...]:
    """One answers-that-hold CartPole arm as processes (parts) of HOLD_SEEDS / PARTS seeds,
    `seeds` in all (`lr` None: no --lr, the protocol's own rates)."""
    per = HOLD_SEEDS // PARTS
    rate = ("--lr", lr) if lr else ()
    return tuple(
        Arm(f"{name}-s{base}", "cartpole", label, flags, size=size,
            lrs=(lr,) if lr else (), group=name,
            budget=("--seeds", str(per), "--seed", str(base), "--steps", str(HOLD_STEPS),
                    *HOLD_EVAL, *rate, "--no-tensorboard"))
        for base in range(0, seeds, per))


HOLD_CARTPOLE_ARMS = (
    *_hold_cartpole("d5d-1e-3", "D5D at 1e-3", "1e-3", "--variant", "D5D"),
    *_hold_cartpole("d5d-3e-3", "D5D at 3e-3", "3e-3", "--variant", "D5D"),
    *_hold_cartpole("d5d-inscale-3e-3", "D5D + input scaling at 3e-3", "3e-3", "--variant",
                    "D5D", "--input-scaling"),
    *_hold_cartpole("reup5-3e-3", "re-uploading hybrid, 5 qubits x 5 layers, at 3e-3",
                    "3e-3", *REUP, "--variant", "D5D"),
    # pqc at each protocol's own rates (both 1e-3; CleanQRL's with its scales' own rates)
    *_hold_cartpole("pqc-cleanqrl", "pqc 4 qubits x 5 layers, CleanQRL's protocol", None,
                    "--variant", "pqc", "--layers", "5", "--protocol", "cleanqrl"),
    *_hold_cartpole("pqc", "pqc 4 qubits x 5 layers, qrl's protocol", None, "--variant",
                    "pqc", "--layers", "5"),
    *_hold_cartpole("mlp-small-1e-3", "classical mlp-small at 1e-3", "1e-3", "--variant",
                    "mlp-small", size="classical-small"),
    *_hold_cartpole("mlp-3e-4", "classical mlp (64, 64) at 3e-4", "3e-4", "--variant", "mlp",
                    size="classical"),
)
HOLD_MINATAR_ARMS = tuple(
    Arm(f"mn-{game}-{key}", "minatar", label, flags, game=game, size=size,
        lrs=HOLD_MINATAR_LRS,
        budget=("--seeds", str(HOLD_MINATAR_SEEDS), "--steps", str(MINATAR_STEPS),
                "--lr", *HOLD_MINATAR_LRS, "--no-tensorboard"))
    for game in MINATAR_GAMES for key, label, flags, size in _MINATAR_VARIANTS
    if key in ("reupload", "minatar-small"))


POLICY_SEEDS = 25  # per CartPole PPO arm: one answers-that-hold part (seeds 0-24)
PPO = ("--algo", "ppo")


# PPO's rates for the hybrid and mlp-small: the best of a 5-seed x 50k-step pilot from
# 2.5e-4 (PureJaxRL's) up (docs/results/policies.md); pqc takes CleanQRL's PPO config.
POLICY_CARTPOLE_ARMS = (
    *_hold_cartpole("ppo-pqc", "pqc 4 qubits x 5 layers as a policy (PPO, CleanQRL's PPO "
                    "config)", None, *PPO, "--variant", "pqc", "--layers", "5", "--envs", "5",
                    "--lr", "1e-2", "--lr-output-scale", "0.1", seeds=POLICY_SEEDS),
    *_hold_cartpole("ppo-reup5-3e-3", "re-uploading hybrid, 5 qubits x 5 layers, as a "
                    "policy (PPO) at 3e-3", "3e-3", *PPO, *REUP, "--variant", "D5D",
                    seeds=POLICY_SEEDS),
    *_hold_cartpole("ppo-mlp-small-1e-2", "classical mlp-small as a policy (PPO) at 1e-2",
                    "1e-2", *PPO, "--variant", "mlp-small", size="classical-small",
                    seeds=POLICY_SEEDS),
)
POLICY_MINATAR_ARMS = (
    Arm("mn-breakout-ppo-reupload", "minatar", "re-uploading hybrid C5D, 5 x 5, as a policy "
        "(PPO)", (*PPO, *REUP, "--variant", "C5D"), game="breakout", lrs=HOLD_MINATAR_LRS,
        budget=("--seeds", str(HOLD_MINATAR_SEEDS), "--steps", str(MINATAR_STEPS),
                "--lr", *HOLD_MINATAR_LRS, "--no-tensorboard")),
)
# (PPO arm, the answers-that-hold DDQN arm it is set against), same model and env steps
POLICY_PAIRS = (("ppo-pqc", "pqc-cleanqrl"), ("ppo-pqc", "pqc"),
                ("ppo-reup5-3e-3", "reup5-3e-3"), ("ppo-mlp-small-1e-2", "mlp-small-1e-3"),
                ("mn-breakout-ppo-reupload", "mn-breakout-reupload"))


@dataclass(frozen=True)
class Study:
    """A study: its name (its page docs/results/<name>.md and data folder
    docs/results/data/<name>/) and its arms in order. `reference`: another study whose
    summaries this one's report reads beside its own, for the arms `pairs` sets against
    this study's (its arm, the other study's arm)."""

    name: str
    arms: tuple[Arm, ...]
    reference: str = ""
    pairs: tuple[tuple[str, str], ...] = ()

    @property
    def cartpole(self) -> tuple[Arm, ...]:
        return tuple(a for a in self.arms if a.env == "cartpole")

    @property
    def minatar(self) -> tuple[Arm, ...]:
        return tuple(a for a in self.arms if a.env == "minatar")

    def select(self, names: list[str] | None) -> tuple[Arm, ...]:
        """The arms named (an arm's or a group's name, "cartpole", "minatar" or a MinAtar
        game), in study order; all arms for None. ValueError naming the choices for an
        unknown name."""
        if not names:
            return self.arms
        groups: dict[str, tuple[Arm, ...]] = {"cartpole": self.cartpole,
                                              "minatar": self.minatar}
        for g in MINATAR_GAMES:
            groups[g] = tuple(a for a in self.minatar if a.game == g)
        for a in self.arms:
            if a.group:
                groups[a.group] = (*groups.get(a.group, ()), a)
        by_name = {a.name: (a,) for a in self.arms}
        unknown = [n for n in names if n not in groups and n not in by_name]
        if unknown:
            parts = sorted({a.group for a in self.arms if a.group})
            raise ValueError(f"unknown arm {unknown[0]!r} in study {self.name}; choose from "
                             f"cartpole, minatar, {', '.join(MINATAR_GAMES)} or an arm: "
                             f"{', '.join([*parts, *by_name])}")
        chosen = {a.name for n in names for a in groups.get(n) or by_name[n]}
        return tuple(a for a in self.arms if a.name in chosen)


STUDIES = {
    "what-makes-it-learn": Study("what-makes-it-learn", ARMS),
    "answers-that-hold": Study("answers-that-hold", HOLD_CARTPOLE_ARMS + HOLD_MINATAR_ARMS),
    "policies": Study("policies", POLICY_CARTPOLE_ARMS + POLICY_MINATAR_ARMS,
                      reference="answers-that-hold", pairs=POLICY_PAIRS),
}
DEFAULT_STUDY = "what-makes-it-learn"


def study(name: str) -> Study:
    """The study called `name` (ValueError naming the studies otherwise)."""
    if name not in STUDIES:
        raise ValueError(f"unknown study {name!r}; choose from {', '.join(STUDIES)}")
    return STUDIES[name]


def select(names: list[str] | None) -> tuple[Arm, ...]:
    """The what-makes-it-learn arms named (see `Study.select`)."""
    return STUDIES[DEFAULT_STUDY].select(names)

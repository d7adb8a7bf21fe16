"""The arms of the "what makes a hybrid learn" study (docs/results/what-makes-it-learn.md):
one command per arm, every arm at the same budget and seeds.

CartPole arms train 5 seeds x 100k steps at three learning rates side by side (15 (lr, seed)
pairs in one process: 1e-3, 3e-4, 1e-4, and 3e-3, 1e-2, 3e-2 for the "-hi" arms); MinAtar
arms 3 seeds x 200k steps at the default rate (1e-3).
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

    @property
    def module(self) -> str:
        return f"experiments.{self.env}"

    def argv(self) -> tuple[str, ...]:
        """The arm's full command line after `python -m <module>` (no --out)."""
        game = ("--game", self.game) if self.game else ()
        budget = MINATAR_BUDGET
        if self.env == "cartpole":
            budget = ("--seeds", "5", "--lr", *self.lrs, "--no-tensorboard")
        return (*game, *self.flags, *budget)

    def command(self) -> str:
        return " ".join(("python -m", self.module, *self.argv()))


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


def select(names: list[str] | None) -> tuple[Arm, ...]:
    """The arms named (an arm's name, "cartpole", "minatar" or a MinAtar game), in study
    order; all arms for None. ValueError naming the choices for an unknown name."""
    if not names:
        return ARMS
    groups = {"cartpole": CARTPOLE_ARMS, "minatar": MINATAR_ARMS,
              **{g: tuple(a for a in MINATAR_ARMS if a.game == g) for g in MINATAR_GAMES}}
    by_name = {a.name: (a,) for a in ARMS}
    unknown = [n for n in names if n not in groups and n not in by_name]
    if unknown:
        raise ValueError(f"unknown arm {unknown[0]!r}; choose from cartpole, minatar, "
                         f"{', '.join(MINATAR_GAMES)} or an arm: {', '.join(by_name)}")
    chosen = {a.name for n in names for a in groups.get(n) or by_name[n]}
    return tuple(a for a in ARMS if a.name in chosen)

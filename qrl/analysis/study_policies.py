"""The "policies" study's tables (docs/results/policies.md): each model trained as a policy
(PPO) set against the same model trained as a Q-function (its answers-that-hold DDQN arm,
read from that study's summaries), at the same env steps per seed.

CartPole: Meyer et al.'s sample complexity at 195 and 475 with bootstrap intervals, rliable's
IQM of the final 100-episode training mean, and per (PPO, DDQN) pair the probability of
improvement and which sample complexity is significantly smaller; a figure of both learning
curves. MinAtar Breakout: per arm and rate, the seeds' 100-episode means and their IQM.
"""

from __future__ import annotations

import dataclasses
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from qrl.analysis.study_arms import Arm, Study
from qrl.analysis.study_hold import (
    CURVE_LABEL,
    REACH,
    SCORE,
    complexity_table,
    final_table,
    minatar_estimates,
    minatar_figure,
    minatar_panels,
    minatar_table,
    pairs_table,
)
from qrl.analysis.study_report import (
    FIGURE_REPS,
    REPS,
    ArmRun,
    _figure_curves,
    _head,
    header,
    rewrite,
)

Run = ArmRun | tuple[Arm, str]


def _as_reference(r: Run) -> Run:
    """A reference (Q-function) arm, its label saying so."""
    arm = _head(r)
    named = dataclasses.replace(arm, label=f"{arm.label} (Q-function: answers-that-hold)")
    return dataclasses.replace(r, arm=named) if isinstance(r, ArmRun) else (named, r[1])


def in_pair_order(study: Study, runs: Sequence[Run], refs: Sequence[Run]) -> list[Run]:
    """The study's arms, each followed by the reference arms `study.pairs` sets against it
    (a reference arm once, where first named)."""
    by_key = {_head(r).name: r for r in refs}
    out: list[Run] = []
    shown: set[str] = set()
    for r in runs:
        out.append(r)
        for mine, theirs in study.pairs:
            if mine == _head(r).name and theirs in by_key and theirs not in shown:
                out.append(_as_reference(by_key[theirs]))
                shown.add(theirs)
    return out


def policies_report(study: Study, runs: Sequence[Run], refs: Sequence[Run], text: str,
                    figures: Path, machine: Mapping[str, Any] | None,
                    deltas: Sequence[float], reps: int = REPS) -> tuple[str, list[Path]]:
    """The policies tables (a block with no summarised PPO arm is left as it is) and the
    CartPole curves and MinAtar figures; the page's new text and the figures written."""
    written: list[Path] = []
    rows = in_pair_order(study, runs, refs)
    cart = [r for r in rows if _head(r).env == "cartpole"]
    mini = [r for r in rows if _head(r).env == "minatar"]
    mine = {a.key for a in study.arms}
    if any(isinstance(r, ArmRun) and r.arm.name in mine for r in cart):
        done = [r for r in cart if isinstance(r, ArmRun)]
        steps = header(done, machine, reps, REACH, "percentile-bootstrap 95% intervals over "
                       "runs (Meyer et al.; `never`: fewer than that fraction reached)")
        text = rewrite(text, "policy-complexity", steps + complexity_table(cart, deltas, reps))
        table, _, _ = final_table(done, reps)
        top = header(done, machine, reps, SCORE)
        text = rewrite(text, "policy-final", top + table)
        text = rewrite(text, "policy-pairs", top + pairs_table(done, deltas, reps,
                                                               only=study.pairs))
        out = figures / f"{study.name}-cartpole-curves.png"
        _figure_curves(done, out, min(reps, FIGURE_REPS), CURVE_LABEL, done[0].thresholds)
        written.append(out)
    elif cart:
        print("note: no CartPole PPO summary: its tables are left as they are",
              file=sys.stderr)
    if any(isinstance(r, ArmRun) and r.arm.name in mine for r in mini):
        done = [r for r in mini if isinstance(r, ArmRun)]
        estimates = minatar_estimates(mini, reps)
        text = rewrite(text, "policy-minatar", header(done, machine, reps)
                       + minatar_table(mini, estimates))
        out = figures / f"{study.name}-minatar.png"
        minatar_figure(minatar_panels(mini, estimates), out)
        written.append(out)
    elif mini:
        print("note: no MinAtar PPO summary: its table is left as it is", file=sys.stderr)
    return text, written

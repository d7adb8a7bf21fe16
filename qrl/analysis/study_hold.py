"""The "answers that hold" page (docs/results/answers-that-hold.md): per CartPole arm of 100
seeds, Meyer et al.'s sample complexity (the env steps by which a fraction delta of the runs
has reached a threshold, qrl/analysis/sample_complexity.py) at 195 and 475 with bootstrap
intervals; rliable's IQM of the final 100-episode training mean and the probability of
improvement between every pair of arms, and which pairs differ significantly. A run's
"reach" is the first env step at which its 100-episode training mean reaches the
threshold. MinAtar: per game, each arm and rate's 100-episode means with their IQM.
"""

from __future__ import annotations

import itertools
import math
import sys
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from qrl.analysis.study_arms import MINATAR_GAMES, Arm, Study
from qrl.analysis.study_report import (
    FIGURE_REPS,
    REPS,
    SEED,
    ArmRun,
    _ci,
    _figure_curves,
    _figure_intervals,
    _figure_profiles,
    _head,
    header,
    improvement,
    interval_estimates,
    rewrite,
)

SCORE = ("each run's mean return over its last 100 training episodes (the 100-episode "
         "training mean, not an evaluation)")
REACH = ("the env steps at which each run's 100-episode training mean (not an evaluation) "
         "first reached the threshold; a sample complexity is the steps by which that "
         "fraction of the runs had")
CONFIDENCE = 0.95
CURVE_LABEL = "IQM over runs of the 100-episode training mean"


def _steps(x: float) -> str:
    return "never" if not math.isfinite(x) else f"{x / 1000:.0f}k"


def _arms(runs: Sequence[ArmRun]) -> dict[str, tuple[ArmRun, str]]:
    """"arm @ lr" -> (run, lr) for every CartPole arm and rate."""
    return {f"{r.arm.name} @ {lr}" if len(r.scores) > 1 else r.arm.name: (r, lr)
            for r in runs for lr in r.scores}


def complexity_table(runs: Sequence[ArmRun | tuple[Arm, str]], deltas: Sequence[float],
                     reps: int = REPS) -> str:
    """Per CartPole arm: runs, runs reaching each threshold, and the sample complexity at
    each delta with its bootstrap interval (Markdown)."""
    from qrl.analysis.sample_complexity import estimate

    done = [r for r in runs if isinstance(r, ArmRun)]
    thresholds = next((r.thresholds for r in done if r.thresholds), (195.0, 475.0))
    cols = [f"{t:.0f}: reached" if i == 0 else f"{t:.0f}: steps for {d:.0%} [95% CI]"
            for t in thresholds for i, d in enumerate((None, *deltas))]
    lines = ["| arm | runs | " + " | ".join(cols) + " |",
             "|---|---:|" + "---|" * len(cols)]
    for r in runs:
        if not isinstance(r, ArmRun):
            lines.append(f"| {r[0].label} | {r[1]} |" + " |" * len(cols))
            continue
        for run, lr in _arms([r]).values():
            label = f"{run.arm.label} @ {lr}" if len(run.scores) > 1 else run.arm.label
            reach = run.reach[lr]
            cells = []
            for j, _ in enumerate(run.thresholds):
                hit = reach[:, j]
                cells.append(f"{int(np.isfinite(hit).sum())} of {hit.size}")
                for d in deltas:
                    e = estimate(hit, d, resamples=reps, confidence=CONFIDENCE, seed=SEED)
                    cells.append(f"{_steps(e.estimate)} [{_steps(e.low)}, {_steps(e.high)}]")
            lines.append(f"| {label} | {reach.shape[0]} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def final_table(runs: Sequence[ArmRun], reps: int = REPS
                ) -> tuple[str, dict[str, np.ndarray], tuple[dict, dict]]:
    """rliable's IQM and mean of the final 100-episode training mean per arm (Markdown),
    the score dict and its interval estimates."""
    scores = {key: run.scores[lr][:, None] for key, (run, lr) in _arms(runs).items()}
    point, ci = interval_estimates(scores, reps) if scores else ({}, {})
    lines = ["| arm | runs | IQM [95% CI] | mean [95% CI] | final eval, mean |",
             "|---|---:|---|---|---:|"]
    for key in sorted(scores, key=lambda k: -point[k][0]):
        run, lr = _arms(runs)[key]
        p, c = point[key], ci[key]
        evals = run.final_eval[lr] if run.final_eval else np.array([np.nan])
        ev = f"{np.nanmean(evals):.0f}" if np.isfinite(evals).any() else "-"
        lines.append(f"| {key} | {scores[key].shape[0]} | {_ci(p[0], c[0][0], c[1][0], 0)} | "
                     f"{_ci(p[1], c[0][1], c[1][1], 0)} | {ev} |")
    return "\n".join(lines), scores, (point, ci)


def pairs_table(runs: Sequence[ArmRun], deltas: Sequence[float], reps: int = REPS,
                only: Sequence[tuple[str, str]] | None = None) -> str:
    """For every pair of CartPole arms (or the pairs `only` names, those with both arms
    summarised): the probability that a run of A beats one of B (rliable, on the final
    100-episode mean) and whether A's sample complexity beats B's at each threshold and
    delta ("A", "B": whose bootstrap interval lies wholly below the other's; "-": neither);
    "differ" when the probability's interval leaves 0.5 or any sample-complexity test says
    so (Markdown)."""
    from qrl.analysis.sample_complexity import outperforms

    arms = _arms(runs)
    chosen = list(itertools.combinations(arms, 2)) if only is None else [
        (a, b) for a, b in only if a in arms and b in arms]
    pairs = {f"{a} vs {b}": (arms[a][0].scores[arms[a][1]][:, None],
                             arms[b][0].scores[arms[b][1]][:, None])
             for a, b in chosen}
    p_imp, ci_imp = improvement(pairs, reps) if pairs else ({}, {})
    thresholds = next((r.thresholds for r in runs if r.thresholds), ())
    cols = [f"fewer steps to {t:.0f} for {d:.0%}" for t in thresholds for d in deltas]
    lines = ["A, B: the arm whose sample-complexity interval lies wholly below the other's "
             "(it needs fewer steps); -: neither. Differ: the interval of P(A beats B) leaves "
             "0.5, or a sample complexity says A or B.", "",
             "| A vs B | P(A beats B) [95% CI] | " + " | ".join(cols) + " | differ? |",
             "|---|---|" + "---|" * len(cols) + "---|"]
    for (a, b), key in zip(chosen, pairs, strict=True):
        p = float(np.ravel(p_imp[key])[0])
        lo, hi = (float(v) for v in np.ravel(ci_imp[key]))
        significant = not lo <= 0.5 <= hi
        cells = []
        (ra, la), (rb, lb) = arms[a], arms[b]
        for j, _ in enumerate(thresholds):
            for d in deltas:
                a_reach, b_reach = ra.reach[la][:, j], rb.reach[lb][:, j]
                o = outperforms(a_reach, b_reach, d, resamples=reps, confidence=CONFIDENCE,
                                seed=SEED)
                reverse = getattr(o, "reverse", None)
                if reverse is None:
                    reverse = outperforms(b_reach, a_reach, d, resamples=reps,
                                          confidence=CONFIDENCE, seed=SEED).significant
                significant |= bool(o.significant) or bool(reverse)
                cells.append("A" if o.significant else "B" if reverse else "-")
        lines.append(f"| {a} vs {b} | {_ci(p, lo, hi, 2)} | " + " | ".join(cells) +
                     f" | {'yes' if significant else 'no'} |")
    return "\n".join(lines)


def minatar_estimates(runs: Sequence[ArmRun | tuple[Arm, str]], reps: int = REPS
                      ) -> tuple[dict, dict]:
    """rliable's IQM and mean with their intervals per summarised MinAtar arm and rate, keyed
    "arm name @ lr" (what minatar_table and minatar_panels show)."""
    done = [r for r in runs if isinstance(r, ArmRun)]
    scores = {f"{r.arm.name} @ {lr}": s[:, None] for r in done for lr, s in r.scores.items()}
    return interval_estimates(scores, reps) if scores else ({}, {})


def minatar_table(runs: Sequence[ArmRun | tuple[Arm, str]], estimates: tuple[dict, dict]
                  ) -> str:
    """Per MinAtar game, arm and rate: the per-seed 100-episode means, their mean and IQM
    with its interval (minatar_estimates) (Markdown)."""
    point, ci = estimates
    lines = ["| game | arm | lr | 100-episode mean, per seed | mean | IQM [95% CI] |",
             "|---|---|---|---|---:|---|"]
    for game in MINATAR_GAMES:
        for r in runs:
            arm = _head(r)
            if arm.game != game:
                continue
            if not isinstance(r, ArmRun):
                lines.append(f"| {game} | {arm.label} | | {r[1]} | | |")
                continue
            for lr, s in r.scores.items():
                p, c = point[f"{arm.name} @ {lr}"], ci[f"{arm.name} @ {lr}"]
                lines.append(f"| {game} | {arm.label} | {lr} | "
                             f"{', '.join(f'{v:.2f}' for v in s)} | {s.mean():.2f} | "
                             f"{_ci(p[0], c[0][0], c[1][0], 2)} |")
    return "\n".join(lines)


def _short(label: str) -> str:
    """An arm's label without its parenthesis, which a Q-function reference keeps as such."""
    head, _, note = label.partition(" (")
    return f"{head}, as a Q-function" if note.startswith("Q-function") else head


def minatar_panels(runs: Sequence[ArmRun | tuple[Arm, str]], estimates: tuple[dict, dict]
                   ) -> dict[str, list[tuple[str, str, float, float, float]]]:
    """Per MinAtar game with a summary, in MINATAR_GAMES order: one row (name "arm @ lr",
    arm label, IQM, its 95% interval's low and high) per arm and rate (minatar_estimates)."""
    point, ci = estimates
    panels: dict[str, list[tuple[str, str, float, float, float]]] = {}
    for game in MINATAR_GAMES:
        for r in (r for r in runs if isinstance(r, ArmRun) and r.arm.game == game):
            for lr in r.scores:
                key = f"{r.arm.name} @ {lr}"
                panels.setdefault(game, []).append(
                    (f"{_short(r.arm.label)} @ {lr}", r.arm.label,
                     float(point[key][0]), float(ci[key][0][0]), float(ci[key][1][0])))
    return panels


def minatar_figure(panels: Mapping[str, Sequence[tuple[str, str, float, float, float]]],
                   path: Path) -> None:
    """One panel per game of minatar_panels (at least one): each arm and rate's IQM with its
    95% interval."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = sorted({row[1] for rows in panels.values() for row in rows})
    colours = {lab: f"C{i}" for i, lab in enumerate(labels)}
    most = max(len(rows) for rows in panels.values())
    fig, axes = plt.subplots(1, len(panels), figsize=(4.2 * len(panels), 0.45 * most + 1.2),
                             squeeze=False)
    first: list[str] = []
    for ax, (game, rows) in zip(axes[0], panels.items(), strict=True):
        for y, (_, label, p, lo, hi) in enumerate(rows):
            ax.errorbar(p, y, xerr=[[p - lo], [hi - p]], fmt="o", capsize=3,
                        color=colours[label])
        names = [row[0] for row in rows]
        # a panel whose rows are the first panel's shows no names of its own
        ax.set_yticks(range(len(names)), names if names != first else [], fontsize=7)
        first = first or names
        ax.invert_yaxis()
        ax.set_title(game)
        ax.set_xlabel("IQM of the final 100-episode mean")
        ax.grid(axis="x", alpha=0.3)
    fig.tight_layout()
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def hold_report(study: Study, runs: Sequence[ArmRun | tuple[Arm, str]], text: str,
                figures: Path, machine: Mapping[str, Any] | None, deltas: Sequence[float],
                reps: int = REPS) -> tuple[str, list[Path]]:
    """The answers-that-hold tables (a block none of whose arms has a summary is left as it
    is) and figures; the page's new text and the figures written."""
    written: list[Path] = []
    cart = [r for r in runs if _head(r).env == "cartpole"]
    mini = [r for r in runs if _head(r).env == "minatar"]
    done = [r for r in cart if isinstance(r, ArmRun)]
    if done:
        top = header(done, machine, reps, SCORE)
        steps = header(done, machine, reps, REACH, "percentile-bootstrap 95% intervals over "
                       "runs (Meyer et al.; `never`: fewer than that fraction reached)")
        text = rewrite(text, "complexity", steps + complexity_table(cart, deltas, reps))
        table, scores, estimates = final_table(done, reps)
        text = rewrite(text, "final", top + table)
        text = rewrite(text, "pairs", top + pairs_table(done, deltas, reps))
        out = figures / f"{study.name}-cartpole.png"
        _figure_intervals(estimates, out, "final 100-episode training mean (CartPole)")
        out2 = figures / f"{study.name}-cartpole-profiles.png"
        _figure_profiles(scores, np.linspace(0, 500, 101), out2,
                         r"final 100-episode training mean $\tau$",
                         min(reps, FIGURE_REPS))
        out3 = figures / f"{study.name}-cartpole-curves.png"
        _figure_curves(done, out3, min(reps, FIGURE_REPS), CURVE_LABEL, done[0].thresholds)
        written += [out, out2, out3]
    elif cart:
        print("note: no CartPole summary: its tables are left as they are", file=sys.stderr)
    if any(isinstance(r, ArmRun) for r in mini):
        minis = [r for r in mini if isinstance(r, ArmRun)]
        estimates = minatar_estimates(mini, reps)
        text = rewrite(text, "minatar", header(minis, machine, reps)
                       + minatar_table(mini, estimates))
        out4 = figures / f"{study.name}-minatar.png"
        minatar_figure(minatar_panels(mini, estimates), out4)
        written.append(out4)
    elif mini:
        print("note: no MinAtar summary: its table is left as it is", file=sys.stderr)
    return text, written

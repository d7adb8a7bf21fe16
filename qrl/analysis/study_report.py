"""The "what makes a hybrid learn" page: per arm, rliable aggregates of its finished run.

Scores are each (value, seed) pair's mean return over its last 100 training episodes
(`results.json`). CartPole: per arm and learning rate, the interquartile mean (IQM) and the
mean over the 5 seeds with stratified-bootstrap 95% intervals, seeds solved (a 100-episode
mean of 195), and performance profiles of the raw return. MinAtar: scores normalised per game
to 0 = random play (the mean of the first 10 training episodes, epsilon ~1, over all of
that game's runs) and 1 = the `minatar` network's mean; IQM and mean over 3 games x 3 seeds
(stratified bootstrap over games), the probability that a hybrid's run beats the classical
network of its size (`minatar-small`), and performance profiles (Agarwal et al., NeurIPS
2021, through `rliable`).
"""

from __future__ import annotations

import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qrl.analysis import results_pages
from qrl.analysis.learning_table import RANDOM_EPISODES, trailing_mean
from qrl.analysis.study_arms import ARMS, MINATAR_GAMES, MINATAR_STEPS, Arm
from qrl.train.runs import FINISHED, load_run, number, series

SOLVED = 195.0
REPS = 10_000  # bootstrap resamples
SEED = 0
CURVE_POINTS = 20  # marks along a run at which the learning curves are read
CURVE_ARMS = ("d5d", "d5q", "d5d-inscale", "reup4", "reup5", "mlp-small", "mlp")


@dataclass(frozen=True)
class ArmRun:
    """One arm's finished run: per grid value (lr), the per-seed scores."""

    arm: Arm
    scores: dict[str, np.ndarray]          # lr text -> last-100 means, one per seed
    solved_at: dict[str, list[float | None]]
    random_play: float | None              # mean of the first RANDOM_EPISODES over seeds
    wall_s: float | None                   # the training's own wall (results.json)
    commit: str | None
    params: int | None
    final_eval: dict[str, np.ndarray] | None = None  # lr -> the final evaluation, per seed
    marks: np.ndarray | None = None        # env steps per seed at which `curves` are read
    curves: dict[str, np.ndarray] | None = None  # lr -> (seeds, marks) last-100 means


def _lr_text(lr: float) -> str:
    """0.001 -> "1e-3" (the spelling of CARTPOLE_LRS)."""
    mantissa, exponent = f"{lr:.0e}".split("e")
    return f"{mantissa}e{int(exponent)}"


def load_arm(root: Path, arm: Arm, count_params: bool = True) -> ArmRun | str:
    """The arm's finished run under `root`, or a few words on why there is none."""
    folder = root / arm.name
    if not folder.is_dir():
        return "not run"
    try:
        run = load_run(folder)
    except ValueError as err:
        return f"unreadable ({err})"
    if run.status != FINISHED or not run.results:
        status = "running or interrupted" if run.status != FINISHED else "no results.json"
        return f"{status}, {run.frames:,.0f} steps per seed so far"
    results = run.results
    last100 = [number(v) for v in results.get("mean_last100_return") or []]
    solved = [number(v) for v in results.get("solved_at_frames") or [None] * len(last100)]
    grid = run.config.get("grid") or [{"lr": run.config.get("agent", {}).get("lr")}
                                      for _ in last100]
    if len(grid) != len(last100) or len(solved) != len(last100) or None in last100:
        return "results.json does not match its grid"
    scores: dict[str, list[float]] = {}
    solved_at: dict[str, list[float | None]] = {}
    curves: dict[str, list[list[float]]] = {}
    evals: dict[str, list[float]] = {}
    final = [number(v) for v in results.get("final_eval_return") or []]
    target = run.target_frames or run.frames
    marks = np.linspace(target / CURVE_POINTS, target, CURVE_POINTS)
    for k, (pair, value, at) in enumerate(zip(grid, last100, solved, strict=True)):
        lr = number(pair.get("lr")) if isinstance(pair, dict) else None
        key = _lr_text(lr) if lr else "default"
        scores.setdefault(key, []).append(float(value))
        solved_at.setdefault(key, []).append(at)
        evals.setdefault(key, []).append(final[k] if k < len(final) and final[k] is not None
                                         else np.nan)
        frames, returns = (np.asarray(x) for x in series(run.metrics.get(k, [])))
        curve = [trailing_mean(frames, returns, m, reached=target) for m in marks]
        curves.setdefault(key, []).append([np.nan if c is None else c for c in curve])
    firsts = [series(recs)[1][:RANDOM_EPISODES] for recs in run.metrics.values()]
    firsts = [float(np.mean(f)) for f in firsts if len(f)]
    params = None
    if count_params:
        from qrl.analysis.minatar_games import model_params

        params = model_params(run.config)[0]
    resolved = run.config.get("resolved") or {}
    return ArmRun(arm, {k: np.asarray(v) for k, v in scores.items()}, solved_at,
                  float(np.mean(firsts)) if firsts else None, number(results.get("wall_s")),
                  str(resolved.get("commit"))[:7] if isinstance(resolved, dict)
                  and resolved.get("commit") else None, params,
                  {k: np.asarray(v) for k, v in evals.items()}, marks,
                  {k: np.asarray(v) for k, v in curves.items()})


def interval_estimates(score_dict: Mapping[str, np.ndarray], reps: int = REPS
                       ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's IQM and mean with stratified-bootstrap 95% intervals: per key, point
    estimates [iqm, mean] and intervals [[lo_iqm, lo_mean], [hi_iqm, hi_mean]]. Each value
    is (runs, tasks)."""
    from rliable import library as rly
    from rliable import metrics

    def aggregate(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)])

    with warnings.catch_warnings():  # arch deprecates random_state; rliable still passes it
        warnings.simplefilter("ignore", FutureWarning)
        return rly.get_interval_estimates(dict(score_dict), aggregate, reps=reps,
                                          random_state=np.random.RandomState(SEED))


def improvement(pairs: Mapping[str, tuple[np.ndarray, np.ndarray]], reps: int = REPS
                ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's average probability that a run of X beats a run of Y, per game then
    averaged, with stratified-bootstrap 95% intervals; values (x[runs, tasks], y[...])."""
    from rliable import library as rly
    from rliable import metrics

    with warnings.catch_warnings():
        warnings.simplefilter("ignore", FutureWarning)
        return rly.get_interval_estimates(dict(pairs), metrics.probability_of_improvement,
                                          reps=reps, random_state=np.random.RandomState(SEED))


def profiles(score_dict: Mapping[str, np.ndarray], taus: np.ndarray
             ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's performance profiles (fraction of runs above tau) with bootstrap bands."""
    from rliable import library as rly

    np.random.seed(SEED)  # create_performance_profile's bootstrap takes no random state
    return rly.create_performance_profile(dict(score_dict), taus, reps=2_000)


def _wall(process: float | None, training: float | None) -> str:
    """"process / training" seconds, "-" for an unknown one."""
    return " / ".join(f"{x:,.0f} s" if x else "-" for x in (process, training))


def _ci(point: float, lo: float, hi: float, digits: int) -> str:
    return f"{point:.{digits}f} [{lo:.{digits}f}, {hi:.{digits}f}]"


def cartpole_table(runs: Sequence[ArmRun | tuple[Arm, str]], walls: Mapping[str, float],
                   reps: int = REPS) -> tuple[str, dict[str, np.ndarray], tuple[dict, dict]]:
    """The CartPole table (Markdown), the score dict behind it ("arm @ lr" -> scores) and
    its interval estimates."""
    done = [r for r in runs if isinstance(r, ArmRun)]
    score_dict = {f"{r.arm.name} @ {lr}": s[:, None] for r in done
                  for lr, s in r.scores.items()}
    point, ci = interval_estimates(score_dict, reps) if score_dict else ({}, {})
    lines = ["| arm | parameters | lr | seeds at 195 (step) | IQM [95% CI] | mean [95% CI] | "
             "per seed | wall (process / training) |",
             "|---|---:|---|---|---|---|---|---|"]
    for r in runs:
        if not isinstance(r, ArmRun):
            arm, why = r
            lines.append(f"| {arm.label} | | | {why} | | | | |")
            continue
        first = True
        for lr in [*r.arm.lrs, *(k for k in r.scores if k not in r.arm.lrs)]:
            if lr not in r.scores:
                continue
            key = f"{r.arm.name} @ {lr}"
            p, c = point[key], ci[key]
            at = [a for a in r.solved_at[lr] if a is not None]
            solved = f"{len(at)} of {len(r.scores[lr])}" + (
                f" ({', '.join(f'{a / 1000:.0f}k' for a in sorted(at))})" if at else "")
            wall = _wall(walls.get(r.arm.name), r.wall_s) if first else ""
            params = f"{r.params:,}" if first and r.params else ""
            lines.append(
                f"| {r.arm.label if first else ''} | {params} | {lr} | {solved} | "
                f"{_ci(p[0], c[0][0], c[1][0], 0)} | "
                f"{_ci(p[1], c[0][1], c[1][1], 0)} | "
                f"{', '.join(f'{v:.0f}' for v in r.scores[lr])} | {wall} |")
            first = False
    return "\n".join(lines), score_dict, (point, ci)


def best_lr(run: ArmRun) -> str:
    """The arm's learning rate with the highest IQM (ties: the larger rate)."""
    from scipy.stats import trim_mean

    return max(run.scores, key=lambda lr: (trim_mean(run.scores[lr], 0.25), float(lr)
                                           if lr != "default" else 0.0))


def minatar_normalised(runs: Sequence[ArmRun]) -> tuple[dict[str, np.ndarray],
                                                        dict[str, tuple[float, float]]]:
    """Per MinAtar variant with all three games finished, its (seeds, games) scores
    normalised to random 0 / `minatar` 1; and per game (random, minatar) used."""
    by_game: dict[str, dict[str, ArmRun]] = {}
    for r in runs:
        by_game.setdefault(r.arm.game or "", {})[r.arm.name.split("-", 2)[2]] = r
    refs: dict[str, tuple[float, float]] = {}
    for game, variants in by_game.items():
        classical = variants.get("minatar")
        randoms = [v.random_play for v in variants.values() if v.random_play is not None]
        if classical is None or not randoms:
            continue
        refs[game] = (float(np.mean(randoms)), float(np.mean(classical.scores["default"])))
    keys = {k for v in by_game.values() for k in v}
    scores = {}
    for key in sorted(keys):
        cols = []
        for game in MINATAR_GAMES:
            r = by_game.get(game, {}).get(key)
            if r is None or game not in refs:
                break
            lo, hi = refs[game]
            cols.append((r.scores["default"] - lo) / (hi - lo))
        else:
            if len({len(c) for c in cols}) == 1:
                scores[key] = np.stack(cols, axis=1)
    return scores, refs


def minatar_tables(runs: Sequence[ArmRun | tuple[Arm, str]], walls: Mapping[str, float],
                   reps: int = REPS) -> tuple[str, dict[str, np.ndarray], tuple[dict, dict]]:
    """The per-game table, then the aggregate table (Markdown), the normalised scores and
    their interval estimates."""
    done = [r for r in runs if isinstance(r, ArmRun)]
    lines = ["| game | model | parameters | random (first 10 episodes) | 100-episode mean at "
             f"{MINATAR_STEPS // 1000}k, per seed | mean | final eval (10 episodes), per seed "
             "| wall (process / training) |",
             "|---|---|---:|---:|---|---:|---|---|"]
    for r in runs:
        if not isinstance(r, ArmRun):
            arm, why = r
            lines.append(f"| {arm.game} | {arm.label} | | | {why} | | | |")
            continue
        s = r.scores["default"]
        final = r.final_eval.get("default") if r.final_eval else None
        evals = "-" if final is None else ", ".join(f"{v:.1f}" for v in final)
        wall = _wall(walls.get(r.arm.name), r.wall_s)
        lines.append(f"| {r.arm.game} | {r.arm.label} | {r.params:,} | "
                     f"{r.random_play:.2f} | {', '.join(f'{v:.2f}' for v in s)} | "
                     f"{s.mean():.2f} | {evals} | {wall} |")
    scores, refs = minatar_normalised(done)
    if not scores:
        return "\n".join(lines), scores, ({}, {})
    point, ci = interval_estimates(scores, reps)
    pairs = {k: (scores[k], scores["minatar-small"]) for k in scores
             if k != "minatar-small" and "minatar-small" in scores}
    p_imp, ci_imp = improvement(pairs, reps) if pairs else ({}, {})
    lines += ["", "| model | normalised IQM [95% CI] | normalised mean [95% CI] | "
              "P(run beats minatar-small) [95% CI] |", "|---|---|---|---|"]
    for key in sorted(scores, key=lambda k: -point[k][0]):
        p, c = point[key], ci[key]
        imp = (_ci(*(float(v) for v in np.ravel([p_imp[key], *np.ravel(ci_imp[key])])), 2)
               if key in p_imp else "-")
        lines.append(f"| {key} | {_ci(p[0], c[0][0], c[1][0], 2)} | "
                     f"{_ci(p[1], c[0][1], c[1][1], 2)} | {imp} |")
    ref_text = "; ".join(f"{g}: random {lo:.2f}, minatar {hi:.2f}" for g, (lo, hi)
                         in refs.items())
    lines += ["", f"Normalisation (0 = random, 1 = minatar): {ref_text}."]
    return "\n".join(lines), scores, (point, ci)


def _figure_intervals(estimates: tuple[dict, dict], path: Path, xlabel: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    from rliable import plot_utils

    point, ci = estimates
    order = sorted(point, key=lambda k: point[k][0])
    fig, _ = plot_utils.plot_interval_estimates(point, ci, ["IQM", "Mean"], algorithms=order,
                                                xlabel=xlabel, subfigure_width=4.0)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    import matplotlib.pyplot as plt

    plt.close(fig)


def _figure_profiles(score_dict: Mapping[str, np.ndarray], taus: np.ndarray, path: Path,
                     xlabel: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    prof, cis = profiles(score_dict, taus)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    colors = dict(zip(score_dict, plt.get_cmap("tab20").colors, strict=False))
    plot_utils.plot_performance_profiles(prof, taus, performance_profile_cis=cis, ax=ax,
                                         colors=colors, xlabel=xlabel)
    lines = ax.get_lines()[:len(score_dict)]  # one line per key, in order (not the bands)
    ax.legend(lines, list(score_dict), fontsize=7, loc="upper right")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _figure_curves(runs: Sequence[ArmRun], path: Path, reps: int = 2_000) -> None:
    """IQM over seeds of the last-100 mean against env steps, each arm at its best lr, with
    stratified-bootstrap 95% bands (rliable)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import library as rly
    from rliable import metrics

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for r in runs:
        lr = best_lr(r)
        curve = r.curves[lr]
        ok = ~np.isnan(curve).any(axis=0)
        data = {"x": curve[:, None, ok]}

        def iqm_per_mark(x: np.ndarray) -> np.ndarray:
            return np.array([metrics.aggregate_iqm(x[..., t]) for t in range(x.shape[-1])])

        with warnings.catch_warnings():
            warnings.simplefilter("ignore", FutureWarning)
            point, ci = rly.get_interval_estimates(data, iqm_per_mark, reps=reps,
                                                   random_state=np.random.RandomState(SEED))
        steps = r.marks[ok] / 1000
        ax.plot(steps, point["x"], label=f"{r.arm.name} @ {lr}")
        ax.fill_between(steps, ci["x"][0], ci["x"][1], alpha=0.15)
    ax.axhline(SOLVED, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("env steps per seed (thousands)")
    ax.set_ylabel("IQM of the last-100 return (5 seeds)")
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def rewrite(text: str, name: str, block: str) -> str:
    """`text` with the span between `<!-- study:NAME -->` and `<!-- /study:NAME -->`
    replaced by `block` (ConfigError unless exactly one such pair)."""
    return results_pages.rewrite(text, name, block, kind="study")


def write_report(root: Path, arms: Sequence[Arm], page: Path, figures: Path,
                 walls: Mapping[str, float], machine: Mapping[str, Any] | None) -> list[Path]:
    """Rewrite the page's study tables from the arms' folders under `root` and draw the
    figures; the files written."""
    runs = [load_arm(root, arm) for arm in arms]
    runs = [r if isinstance(r, ArmRun) else (arm, r) for arm, r in zip(arms, runs, strict=True)]
    commits = sorted({r.commit for r in runs if isinstance(r, ArmRun) and r.commit})
    where = (machine or {}).get("machine", "this machine")
    header = (f"Runs of commit{'s' if len(commits) > 1 else ''} {', '.join(commits) or '-'} "
              f"on {where}; scores are each seed's mean return over its last 100 training "
              f"episodes; intervals are rliable's stratified-bootstrap 95% CIs "
              f"({REPS:,} resamples).\n\n")
    text = page.read_text()
    if "<!-- study:commands -->" in text:
        rows = ["| arm | command |", "|---|---|"]
        rows += [f"| `{a.name}` | `{a.command()}` |" for a in ARMS]  # every arm, always
        text = rewrite(text, "commands", "\n".join(rows))
    written = [page]
    figures.mkdir(parents=True, exist_ok=True)
    cart = [r for r in runs if (r.arm if isinstance(r, ArmRun) else r[0]).env == "cartpole"]
    mini = [r for r in runs if (r.arm if isinstance(r, ArmRun) else r[0]).env == "minatar"]
    if cart:
        table, scores, estimates = cartpole_table(cart, walls)
        text = rewrite(text, "cartpole", header + table)
        if scores:
            best = {f"{r.arm.name} @ {best_lr(r)}": r.scores[best_lr(r)][:, None]
                    for r in cart if isinstance(r, ArmRun)}
            out = figures / "what-makes-it-learn-cartpole.png"
            _figure_intervals(estimates, out, "last-100 return (CartPole, 5 seeds)")
            out2 = figures / "what-makes-it-learn-cartpole-profiles.png"
            _figure_profiles(best, np.linspace(0, 500, 101), out2,
                             r"last-100 return $\tau$ (each arm at its best lr)")
            written += [out, out2]
            shown = [r for r in cart if isinstance(r, ArmRun) and r.arm.name in CURVE_ARMS]
            if shown:
                out3 = figures / "what-makes-it-learn-cartpole-curves.png"
                _figure_curves(shown, out3)
                written.append(out3)
    if mini:
        table, scores, estimates = minatar_tables(mini, walls)
        text = rewrite(text, "minatar", header + table)
        if scores:
            out = figures / "what-makes-it-learn-minatar.png"
            _figure_intervals(estimates, out, "normalised score (0 random, 1 minatar)")
            out2 = figures / "what-makes-it-learn-minatar-profiles.png"
            _figure_profiles(scores, np.linspace(-0.25, 1.5, 71), out2,
                             r"normalised score $\tau$ (3 games x 3 seeds)")
            written += [out, out2]
    page.write_text(text)
    return written


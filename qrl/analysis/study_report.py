"""The "what makes a hybrid learn" page: per arm, rliable aggregates of its finished run,
read from the arm's summary (qrl/analysis/study_summary.py; no run folder needed).

Scores are each (value, seed) pair's mean return over its last 100 training episodes
(the run's `results.json`, kept in its summary). CartPole: per arm and learning rate, the
interquartile mean (IQM) and the mean over the 5 seeds with stratified-bootstrap 95%
intervals, seeds solved (a 100-episode mean of 195), and performance profiles of the raw
return. MinAtar: scores normalised per game to 0 = random play (the mean of the first 10
training episodes, epsilon ~1, over all of that game's runs) and 1 = the `minatar`
network's mean; IQM and mean over 3 games x 3 seeds (stratified bootstrap over games), the
probability that a hybrid's run beats the classical network of its size (`minatar-small`),
and performance profiles (Agarwal et al., NeurIPS 2021, through `rliable`).
"""

from __future__ import annotations

import dataclasses
import sys
import warnings
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from qrl.analysis import results_pages
from qrl.analysis.study_arms import MINATAR_GAMES, MINATAR_STEPS, Arm, Study
from qrl.train.runs import FINISHED, load_run

SOLVED = 195.0
REPS = 10_000  # bootstrap resamples
SEED = 0
FIGURE_REPS = 2_000  # bootstrap resamples of the figures' bands (a report's --resamples caps it)
CURVE_ARMS = ("d5d", "d5q", "d5d-inscale", "reup4", "reup5", "mlp-small", "mlp")


@dataclass(frozen=True)
class ArmRun:
    """One arm's finished runs (read from its summaries): per grid value (lr), per seed."""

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
    reach: dict[str, np.ndarray] | None = None   # lr -> (seeds, thresholds) steps, inf: never
    thresholds: tuple[float, ...] = ()
    process_wall: float | None = None      # the runner's wall of the arm's commands
    machine: str | None = None


def from_summaries(arm: Arm, summaries: Sequence[Mapping[str, Any]]) -> ArmRun:
    """The ArmRun of `arm` from its parts' summaries (study_summary; one for most arms)."""
    scores: dict[str, list[float]] = {}
    solved_at: dict[str, list[float | None]] = {}
    curves: dict[str, list[list[float]]] = {}
    evals: dict[str, list[float]] = {}
    reach: dict[str, list[list[float]]] = {}
    firsts = []
    for summary in summaries:
        for run in summary["runs"]:
            key = run["lr"]
            scores.setdefault(key, []).append(float(run["last100"]))
            solved_at.setdefault(key, []).append(run["solved_at"])
            evals.setdefault(key, []).append(np.nan if run["final_eval"] is None
                                             else run["final_eval"])
            curves.setdefault(key, []).append([np.nan if c is None else c
                                               for c in run["curve"]])
            reach.setdefault(key, []).append([np.inf if r is None else r
                                              for r in run["reach"]])
            if run["first10"] is not None:
                firsts.append(run["first10"])
    first = summaries[0]

    def total(key: str) -> float | None:
        values = [s[key] for s in summaries]
        return None if None in values else float(sum(values))

    commits = sorted({s["commit"] for s in summaries if s["commit"]})
    params = first["params"]
    return ArmRun(arm, {k: np.asarray(v) for k, v in scores.items()}, solved_at,
                  float(np.mean(firsts)) if firsts else None, total("training_wall_s"),
                  ", ".join(commits) or None, int(params) if params is not None else None,
                  {k: np.asarray(v, float) for k, v in evals.items()},
                  np.asarray(first["marks"], float),
                  {k: np.asarray(v, float) for k, v in curves.items()},
                  {k: np.asarray(v, float).reshape(len(v), -1) for k, v in reach.items()},
                  tuple(first["thresholds"]), total("process_wall_s"),
                  next((s["machine"] for s in summaries if s["machine"]), None))


def load_arm(root: Path, arm: Arm, count_params: bool = True) -> ArmRun | str:
    """The arm's finished run folder under `root` read through its summary, or a few words
    on why there is none."""
    from qrl.analysis.study_summary import summarize_folder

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
    try:
        summary = summarize_folder(folder, arm, count_params=count_params)
    except ValueError as err:
        return "results.json does not match its grid" if "does not match" in str(err) \
            else str(err)
    return from_summaries(arm, [summary])


def load_summaries(data: Path, arms: Sequence[Arm]) -> list[ArmRun | tuple[Arm, str]]:
    """Per reported arm (parts merged under their group, in study order), its ArmRun from
    the summaries in `data`, or (arm, why not)."""
    from qrl.analysis.study_summary import read_summary

    groups: dict[str, list[Arm]] = {}
    for arm in arms:
        groups.setdefault(arm.key, []).append(arm)
    out: list[ArmRun | tuple[Arm, str]] = []
    for parts in groups.values():
        found = [(a, read_summary(data, a.name)) for a in parts]
        have = [s for _, s in found if s is not None]
        head = dataclasses.replace(parts[0], name=parts[0].key) if parts[0].group else parts[0]
        if not have:
            out.append((head, "not run"))
        else:
            run = from_summaries(head, have)
            if len(have) < len(parts):
                missing = [a.name for a, s in found if s is None]
                print(f"note: {head.name}: {len(have)} of {len(parts)} parts summarised "
                      f"(missing {', '.join(missing)})", file=sys.stderr)
            out.append(run)
    return out


def _bootstrap(score_dict: Mapping[str, Any], func: Any, reps: int
               ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's interval estimates of `func`, each key's bootstrap drawn from the global
    NumPy generator seeded with SEED afresh (rliable's StratifiedBootstrap draws from
    np.random, not from the random state it is given), so a key's interval depends on its
    scores alone: not on the other keys or on what ran before. The global state is put
    back afterwards."""
    from rliable import library as rly

    saved = np.random.get_state()
    points, intervals = {}, {}
    try:
        for key, scores in score_dict.items():
            np.random.seed(SEED)
            with warnings.catch_warnings():  # arch deprecates random_state; rliable passes it
                warnings.simplefilter("ignore", FutureWarning)
                p, c = rly.get_interval_estimates({key: scores}, func, reps=reps,
                                                  random_state=np.random.RandomState(SEED))
            points[key], intervals[key] = p[key], c[key]
    finally:
        np.random.set_state(saved)
    return points, intervals


def interval_estimates(score_dict: Mapping[str, np.ndarray], reps: int = REPS
                       ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's IQM and mean with stratified-bootstrap 95% intervals: per key, point
    estimates [iqm, mean] and intervals [[lo_iqm, lo_mean], [hi_iqm, hi_mean]]. Each value
    is (runs, tasks)."""
    from rliable import metrics

    def aggregate(x: np.ndarray) -> np.ndarray:
        return np.array([metrics.aggregate_iqm(x), metrics.aggregate_mean(x)])

    return _bootstrap(score_dict, aggregate, reps)


def improvement(pairs: Mapping[str, tuple[np.ndarray, np.ndarray]], reps: int = REPS
                ) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's average probability that a run of X beats a run of Y, per game then
    averaged, with stratified-bootstrap 95% intervals; values (x[runs, tasks], y[...])."""
    from rliable import metrics

    return _bootstrap(pairs, metrics.probability_of_improvement, reps)


def profiles(score_dict: Mapping[str, np.ndarray], taus: np.ndarray,
             reps: int = FIGURE_REPS) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """rliable's performance profiles (fraction of runs above tau) with bootstrap bands."""
    from rliable import library as rly

    np.random.seed(SEED)  # create_performance_profile's bootstrap takes no random state
    return rly.create_performance_profile(dict(score_dict), taus, reps=reps)


def _process(run: ArmRun, walls: Mapping[str, float]) -> float | None:
    """The arm's process wall: its summaries', else the study folder's walls.jsonl."""
    return run.process_wall if run.process_wall is not None else walls.get(run.arm.name)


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
            wall = _wall(_process(r, walls), r.wall_s) if first else ""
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
        wall = _wall(_process(r, walls), r.wall_s)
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
                     xlabel: str, reps: int = FIGURE_REPS) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import plot_utils

    prof, cis = profiles(score_dict, taus, reps)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    colors = dict(zip(score_dict, plt.get_cmap("tab20").colors, strict=False))
    plot_utils.plot_performance_profiles(prof, taus, performance_profile_cis=cis, ax=ax,
                                         colors=colors, xlabel=xlabel)
    lines = ax.get_lines()[:len(score_dict)]  # one line per key, in order (not the bands)
    ax.legend(lines, list(score_dict), fontsize=7, loc="upper right")
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def _figure_curves(runs: Sequence[ArmRun], path: Path, reps: int = FIGURE_REPS,
                   ylabel: str = "IQM of the last-100 return (5 seeds)",
                   thresholds: Sequence[float] = (SOLVED,)) -> None:
    """IQM over seeds of the last-100 mean against env steps, each arm at its best lr, with
    stratified-bootstrap 95% bands (rliable); a dashed line at each threshold."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from rliable import metrics

    fig, ax = plt.subplots(figsize=(7, 4.2))
    for r in runs:
        lr = best_lr(r)
        curve = r.curves[lr]
        ok = ~np.isnan(curve).any(axis=0)
        data = {"x": curve[:, None, ok]}

        def iqm_per_mark(x: np.ndarray) -> np.ndarray:
            return np.array([metrics.aggregate_iqm(x[..., t]) for t in range(x.shape[-1])])

        point, ci = _bootstrap(data, iqm_per_mark, reps)
        steps = r.marks[ok] / 1000
        label = f"{r.arm.name} @ {lr}" if lr != "default" else r.arm.name
        ax.plot(steps, point["x"], label=f"{label} ({curve.shape[0]} runs)")
        ax.fill_between(steps, ci["x"][0], ci["x"][1], alpha=0.15)
    for t in thresholds:
        ax.axhline(t, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("env steps per seed (thousands)")
    ax.set_ylabel(ylabel)
    ax.legend(fontsize=7)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)


def rewrite(text: str, name: str, block: str) -> str:
    """`text` with the span between `<!-- study:NAME -->` and `<!-- /study:NAME -->`
    replaced by `block` (ConfigError unless exactly one such pair)."""
    return results_pages.rewrite(text, name, block, kind="study")



def _head(r: ArmRun | tuple[Arm, str]) -> Arm:
    return r.arm if isinstance(r, ArmRun) else r[0]


def header(done: Sequence[ArmRun], machine: Mapping[str, Any] | None, reps: int = REPS,
           score: str = "each seed's mean return over its last 100 training episodes",
           intervals: str = "rliable's stratified-bootstrap 95% CIs") -> str:
    """The line above a study table: commits, machine, what a score is, the intervals."""
    commits = sorted({c for r in done if r.commit for c in r.commit.split(", ")})
    where = next((r.machine for r in done if r.machine), None) or (machine or {}).get(
        "machine", "this machine")
    return (f"Runs of commit{'s' if len(commits) > 1 else ''} {', '.join(commits) or '-'} "
            f"on {where}; scores are {score}; intervals are {intervals} ({reps:,} "
            "resamples).\n\n")


def _learn_report(study: Study, runs: Sequence[ArmRun | tuple[Arm, str]], text: str,
                  figures: Path, walls: Mapping[str, float], machine: Mapping[str, Any] | None,
                  reps: int) -> tuple[str, list[Path]]:
    """The what-makes-it-learn tables and figures."""
    written: list[Path] = []
    cart = [r for r in runs if _head(r).env == "cartpole"]
    mini = [r for r in runs if _head(r).env == "minatar"]
    prefix = figures / study.name
    if any(isinstance(r, ArmRun) for r in cart):
        done = [r for r in cart if isinstance(r, ArmRun)]
        table, scores, estimates = cartpole_table(cart, walls, reps)
        text = rewrite(text, "cartpole", header(done, machine, reps) + table)
        best = {f"{r.arm.name} @ {best_lr(r)}": r.scores[best_lr(r)][:, None] for r in done}
        out = Path(f"{prefix}-cartpole.png")
        _figure_intervals(estimates, out, "last-100 return (CartPole, 5 seeds)")
        out2 = Path(f"{prefix}-cartpole-profiles.png")
        _figure_profiles(best, np.linspace(0, 500, 101), out2,
                         r"last-100 return $\tau$ (each arm at its best lr)",
                         min(reps, FIGURE_REPS))
        written += [out, out2]
        shown = [r for r in done if r.arm.name in CURVE_ARMS]
        if shown:
            out3 = Path(f"{prefix}-cartpole-curves.png")
            _figure_curves(shown, out3, min(reps, FIGURE_REPS))
            written.append(out3)
    elif cart:
        print("note: no CartPole summary: its table is left as it is", file=sys.stderr)
    if any(isinstance(r, ArmRun) for r in mini):
        done = [r for r in mini if isinstance(r, ArmRun)]
        table, scores, estimates = minatar_tables(mini, walls, reps)
        text = rewrite(text, "minatar", header(done, machine, reps) + table)
        if scores:
            out = Path(f"{prefix}-minatar.png")
            _figure_intervals(estimates, out, "normalised score (0 random, 1 minatar)")
            out2 = Path(f"{prefix}-minatar-profiles.png")
            _figure_profiles(scores, np.linspace(-0.25, 1.5, 71), out2,
                             r"normalised score $\tau$ (3 games x 3 seeds)",
                             min(reps, FIGURE_REPS))
            written += [out, out2]
    elif mini:
        print("note: no MinAtar summary: its tables are left as they are", file=sys.stderr)
    return text, written


def write_report(study: Study, arms: Sequence[Arm], data: Path, page: Path, figures: Path,
                 walls: Mapping[str, float], machine: Mapping[str, Any] | None,
                 deltas: Sequence[float] = (0.5, 0.9), reps: int = REPS) -> list[Path]:
    """Rewrite the page's study tables from the arms' summaries in `data` (no run folder
    needed) and draw the figures; the files written. A table none of whose arms has a
    summary is left as it is."""
    runs = load_summaries(data, arms)
    text = page.read_text()
    if "<!-- study:commands -->" in text:
        rows = ["| arm | command |", "|---|---|"]
        rows += [f"| `{a.name}` | `{a.command()}` |" for a in study.arms]  # every arm, always
        text = rewrite(text, "commands", "\n".join(rows))
    figures.mkdir(parents=True, exist_ok=True)
    if study.reference:
        from qrl.analysis.study_arms import study as named
        from qrl.analysis.study_policies import policies_report

        other = named(study.reference)
        wanted = sorted({b for _, b in study.pairs})
        refs = load_summaries(data.parent / other.name, other.select(wanted))
        text, written = policies_report(study, runs, refs, text, figures, machine, deltas,
                                        reps)
    elif study.name == "answers-that-hold":
        from qrl.analysis.study_hold import hold_report

        text, written = hold_report(study, runs, text, figures, machine, deltas, reps)
    else:
        text, written = _learn_report(study, runs, text, figures, walls, machine, reps)
    page.write_text(text)
    return [page, *written]

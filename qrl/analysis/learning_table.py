"""How far a run has learned: random play, the 100-episode mean return at given frame
counts, and the evaluations, read from a run folder's metrics (nothing is executed)."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from qrl.train.runs import (
    ATARI_GAMES,
    config_game,
    load_config,
    load_metrics,
    load_results,
    number,
    protocol_of,
    series,
)

RANDOM_EPISODES = 10  # the first training episodes, played at epsilon ~1
WINDOW = 100          # the trailing window of training episodes


@dataclass(frozen=True)
class LearningRow:
    """One run (all its seeds pooled per seed, then averaged) at the table's frame marks."""

    run: str
    variant: str
    game: str
    protocol: str
    seeds: int
    frames_done: float
    random_play: float | None             # mean return of the first RANDOM_EPISODES
    at_marks: tuple[float | None, ...]    # 100-episode mean ending at each mark
    last100: float | None                 # 100-episode mean at the newest episode
    evals: tuple[tuple[float, float], ...]  # (frames, mean evaluation return)
    final_eval: float | None              # the run's final evaluation (finished runs)
    atari: bool = True                    # frames are emulator frames (else env steps)

    def ratio_to_random(self) -> float | None:
        if self.last100 is None or not self.random_play:
            return None
        return self.last100 / self.random_play


def trailing_mean(frames: np.ndarray, returns: np.ndarray, mark: float,
                  window: int = WINDOW, reached: float = 0.0) -> float | None:
    """Mean of the last `window` episodes that ended at or before `mark` frames (None if
    the run has not reached `mark`: its last episode's end, or `reached`, the frames a
    finished run trained, whose last episode may end a few frames short of them)."""
    if frames.size == 0 or max(frames[-1], reached) < mark:
        return None
    upto = returns[frames <= mark]
    return float(np.mean(upto[-window:])) if upto.size else None


def learning_row(run_dir: str | Path, marks: tuple[float, ...]) -> LearningRow:
    """The row of one run folder."""
    run_dir = Path(run_dir)
    config = load_config(run_dir)
    per_seed = load_metrics(run_dir)
    results = load_results(run_dir) or {}
    reached = (number(config.get("total_frames")) or 0.0) if results.get("finished") else 0.0
    randoms, at, last, done, evals = [], [], [], [], {}
    for records in per_seed.values():
        f, r = (np.asarray(x) for x in series(records))
        if r.size:
            randoms.append(float(np.mean(r[:RANDOM_EPISODES])))
            last.append(float(np.mean(r[-WINDOW:])))
            done.append(max(float(f[-1]), reached))
        at.append([trailing_mean(f, r, m, reached=reached) for m in marks])
        for fe, re in zip(*series(records, kind="eval"), strict=True):
            evals.setdefault(fe, []).append(re)
    final = results.get("final_eval_return") if results.get("finished") else None
    final = [x for x in final if number(x) is not None] if isinstance(final, list) else None
    game = config_game(config) or "?"
    atari = is_atari(config, game)

    def mean(values: list[float | None]) -> float | None:
        values = [v for v in values if v is not None]
        return float(np.mean(values)) if values and len(values) == len(per_seed) else None

    return LearningRow(
        run=run_dir.name, variant=str(config.get("variant", "?")),
        game=game, protocol=protocol_of(config) if atari else "-",
        seeds=len(per_seed), frames_done=min(done) if done else 0.0,
        random_play=mean(randoms),
        at_marks=tuple(mean([a[i] for a in at]) for i in range(len(marks))),
        last100=mean(last),
        evals=tuple((fe, float(np.mean(v))) for fe, v in sorted(evals.items())),
        final_eval=float(np.mean(final)) if final else None, atari=atari,
    )


def is_atari(config: dict, game: str) -> bool:
    """Whether a run played Atari (its frames are emulator frames and its agent settings
    one of the Atari protocols); CartPole and MinAtar count environment steps."""
    env = config.get("env")
    backend = env.get("backend") if isinstance(env, dict) else None
    if isinstance(backend, str):
        return backend == "atari"
    return game in ATARI_GAMES


def amount(x: float, atari: bool) -> str:
    """A frame count as the table shows it: millions of frames (Atari) or env steps."""
    return f"{x / 1e6:.2f}M" if atari else f"{x:,.0f} steps"


def markdown(rows: list[LearningRow], marks: tuple[float, ...]) -> str:
    """A Markdown table of the rows."""
    def num(x: float | None) -> str:
        return "" if x is None else f"{x:.2f}"

    heads = [f"{m / 1e6:g}M" for m in marks]
    lines = ["| run | variant | protocol | frames (Atari) / steps | random | "
             + " | ".join(heads)
             + " | last 100 | x random | evals (frames: return) | final eval |",
             "|" + "---|" * (9 + len(marks))]
    for r in rows:
        ratio = r.ratio_to_random()
        evals = ", ".join(f"{fe / 1e6:.1f}M: {v:.1f}" if r.atari else f"{fe:,.0f}: {v:.1f}"
                          for fe, v in r.evals)
        lines.append(
            f"| {r.run} | {r.variant} | {r.protocol} | {amount(r.frames_done, r.atari)} | "
            f"{num(r.random_play)} | " + " | ".join(num(a) for a in r.at_marks)
            + f" | {num(r.last100)} | {'' if ratio is None else f'{ratio:.1f}x'} | {evals} | "
            f"{num(r.final_eval)} |")
    return "\n".join(lines)

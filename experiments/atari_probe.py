"""`python -m experiments.atari_probe RUN [RUN ...]`: play each Atari run's newest network
and report where its steps go (Breakout: the serve after a lost life, or waiting for it).

    python -m experiments.atari_probe runs/nature-breakout --games 20 --epsilon 0.01
    python -m experiments.atari_probe --random --game breakout --games 100   # the baseline
"""

from __future__ import annotations

import json
from pathlib import Path

from experiments._cli import Parser, description, guarded, positive
from qrl.analysis.atari_probe import Probe, load_q_function, probe
from qrl.envs.atari import check_game
from qrl.errors import ConfigError


def row(name: str, frames: str, p: Probe) -> str:
    share = " ".join(f"{x:.2f}" for x in p.actions / max(int(p.actions.sum()), 1))
    return (f"{name:<28}{frames:>10}{p.mean_return:>8.2f} +- {p.stderr:<5.2f}"
            f"{p.lengths.mean():>8.0f}{p.serves.mean():>8.2f}{p.wait_per_serve:>9.1f}"
            f"{p.wait_fraction:>8.2f}{p.q_std:>9.1e}   {share}")


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m experiments.atari_probe", description=description(__doc__))
    p.add_argument("runs", nargs="*", type=Path, help="Atari run folders (newest checkpoint)")
    p.add_argument("--random", action="store_true", help="also probe uniformly random play")
    p.add_argument("--game", help="the game of --random (left out: the first run's)")
    p.add_argument("--games", type=positive, default=20, help="finished games per policy")
    p.add_argument("--envs", type=positive, default=8, help="emulators played in parallel")
    p.add_argument("--epsilon", type=float, default=0.01,
                   help="exploration while probing (training's final epsilon: 0.01)")
    p.add_argument("--sticky", type=float, default=None,
                   help="repeat-action probability (left out: each run's own; random play: 0)")
    p.add_argument("--run-seed", type=int, default=0, help="which of a run's seeds to play")
    p.add_argument("--seed", type=int, default=0, help="the probe's games and exploration")
    p.add_argument("--out", type=Path, help="also write every probe's games to this JSON file")
    args = p.parse_args(argv)
    if not 0.0 <= args.epsilon <= 1.0:
        raise ConfigError(f"--epsilon must be in [0, 1], got {args.epsilon}")
    if not args.runs and not args.random:
        raise ConfigError("name at least one run folder, or --random (with --game)")
    loaded = [(run, *load_q_function(run, args.run_seed)) for run in args.runs]
    game = args.game or (loaded[0][2]["game"] if loaded else None)
    if game is None:
        raise ConfigError("--random needs --game (or a run folder to take the game from)")
    check_game(game)
    for run, _, meta in loaded:
        if meta["game"] != game:
            raise ConfigError(f"{run} plays {meta['game']}, not {game}; probe one game at a time")
    print(f"{game}, {args.games} games per policy, epsilon {args.epsilon}, seed {args.seed}")
    print(f"{'policy':<28}{'frames':>10}{'return':>8}{'':>9}{'length':>8}{'serves':>8}"
          f"{'wait/srv':>9}{'waiting':>8}{'Q std':>9}   action share")
    results = {}
    jobs = [(str(run), f"{meta.get('frames', 0):,}", q, meta["sticky"])
            for run, q, meta in loaded]
    if args.random:
        jobs.append(("random", "-", None, 0.0))
    for name, frames, q, own_sticky in jobs:
        eps = 1.0 if q is None else args.epsilon
        sticky = own_sticky if args.sticky is None else args.sticky
        result = probe(q, game, args.games, args.envs, args.seed, eps, sticky)
        print(row(Path(name).name if q is not None else name, frames, result), flush=True)
        results[name] = dict(result.to_dict(), frames=frames, sticky=sticky)
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(results, indent=1))
    return 0


if __name__ == "__main__":
    guarded(main)

"""`python -m experiments.random_play --game breakout`: random play's mean return over many
games (mean, standard error, median length), the baseline for Atari learning curves."""

from __future__ import annotations

import json
from pathlib import Path

from experiments._cli import Parser, description, guarded, positive
from qrl.analysis.random_play import random_play
from qrl.envs.atari import check_game


def main(argv: list[str] | None = None) -> int:
    p = Parser(prog="python -m experiments.random_play", description=description(__doc__))
    p.add_argument("--game", default="breakout")
    p.add_argument("--games", type=positive, default=400, help="finished games to average")
    p.add_argument("--envs", type=positive, default=8, help="emulators played in parallel")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sticky", type=float, default=0.0,
                   help="repeat_action_probability (Machado et al. 2018: 0.25)")
    p.add_argument("--out", type=Path, help="also write every game's return to this JSON file")
    args = p.parse_args(argv)
    check_game(args.game)  # one ConfigError line for an unknown game or a missing ROM;
    # a bad --sticky gets its one line from make_atari's check_game_options
    result = random_play(args.game, args.games, args.envs, args.seed, args.sticky)
    print(f"{args.game} random play, {args.games} games (seed {args.seed}, sticky "
          f"{args.sticky}): mean return {result.mean:.3f} +- {result.stderr:.3f} (s.e.), "
          f"median length {result.median_length:.0f} agent steps")
    if args.out:
        args.out.parent.mkdir(parents=True, exist_ok=True)
        args.out.write_text(json.dumps(result.to_dict(), indent=1))
    return 0


if __name__ == "__main__":
    guarded(main)

"""CleanQRL's own `dqn_quantum.py` on its CartPole benchmark config, unmodified: one seed.

    benchmarks/peers/.venv-cleanqrl/bin/python benchmarks/peers/cleanqrl_dqn_peer.py \
        CLEANQRL_CHECKOUT OUT_DIR --steps 5000 --seed 0 [--device lightning.qubit]

Loads configs/benchmarks/dqn_quantum_cartpole.yaml, turns wandb and model saving off, sets
`total_timesteps`, `seed`, the device and the report folder, fixes torch to one thread and
calls the script's `dqn_quantum(config)`. The only addition is a clock: `gym.make` is wrapped
so that every env step's time is noted (the script's own SPS records carry no step count).
Prints one JSON line: wall, steps/s over the run and after learning starts, and the episode
returns against steps (its `result.json`).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time

CONFIG = "configs/benchmarks/dqn_quantum_cartpole.yaml"


def arguments(doc: str, steps: int) -> argparse.Namespace:
    """The peer wrappers' command line (checkout, report folder, steps, seed, device)."""
    p = argparse.ArgumentParser(description=doc,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("cleanqrl", help="a checkout of georgkruse/cleanqrl")
    p.add_argument("out", help="the folder for the script's result.json")
    p.add_argument("--steps", type=int, default=steps)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--device", default=None, help="PennyLane device (default: the config's)")
    p.add_argument("--diff-method", default=None, help="default: the config's")
    return p.parse_args()


def clocked_env_steps() -> list[float]:
    """One torch thread, and `gym.make` wrapped so that every env step's time is appended to
    the list returned (filled as the script runs)."""
    import gymnasium as gym
    import torch

    torch.set_num_threads(1)
    clock: list[float] = []
    make = gym.make

    class StepClock(gym.Wrapper):
        def step(self, action):
            out = self.env.step(action)
            clock.append(time.perf_counter())
            return out

    gym.make = lambda *a, **k: StepClock(make(*a, **k))
    return clock


def script_config(args: argparse.Namespace, config_file: str) -> dict:
    """The checkout's benchmark config with wandb and saving off and the run's own steps,
    seed, report folder and (if given) device and diff method; the report folder made."""
    import yaml

    with open(os.path.join(args.cleanqrl, config_file)) as f:
        config = yaml.safe_load(f)
    config.update(wandb=False, save_model=False, total_timesteps=args.steps, seed=args.seed,
                  path=args.out, trial_name=f"seed{args.seed}")
    if args.device:
        config["device"] = args.device
    if args.diff_method:
        config["diff_method"] = args.diff_method
    os.makedirs(args.out, exist_ok=True)
    sys.path.insert(0, os.path.join(args.cleanqrl, "cleanqrl"))
    return config


def main() -> None:
    args = arguments(__doc__, 5000)
    clock = clocked_env_steps()
    config = script_config(args, CONFIG)
    from dqn_quantum import dqn_quantum

    start = time.perf_counter()
    dqn_quantum(config)
    wall = time.perf_counter() - start

    episodes = []
    with open(os.path.join(args.out, "result.json")) as f:
        for line in f:
            rec = json.loads(line)
            if "episode_reward" in rec:
                episodes.append((int(rec["global_step"]) + 1, float(rec["episode_reward"])))
    starts = int(config["learning_starts"])
    learning = None
    if len(clock) > starts + 1 and clock[-1] > clock[starts]:
        learning = (len(clock) - 1 - starts) / (clock[-1] - clock[starts])
    print(json.dumps({"peer": "cleanqrl", "seed": args.seed, "steps": args.steps,
                      "device": config["device"], "diff_method": config["diff_method"],
                      "wall_s": round(wall, 2), "steps_per_s": round(args.steps / wall, 2),
                      "learning_steps_per_s": learning and round(learning, 2),
                      "episodes": episodes}))


if __name__ == "__main__":
    main()

"""Every benchmark's `--help` answers at once, runs nothing, and shows its defaults."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
# The command-line benchmarks (a module with a __main__ block); the peers run in their own venvs.
CLIS = sorted(p.stem for p in BENCHMARKS.glob("*.py") if "__main__" in p.read_text())


def test_the_benchmark_list_is_what_users_run():
    assert set(CLIS) == {"atari_envs", "byte_identity", "cleanqrl_dqn", "cleanqrl_ppo", "gpu",
                         "minatar_pair", "probe", "purejaxrl_ppo", "run_all", "seed_scaling",
                         "simulator", "train_throughput", "workload"}


@pytest.mark.parametrize("name", CLIS)
def test_help_shows_defaults_and_runs_nothing(name):
    done = subprocess.run([sys.executable, "-m", f"benchmarks.{name}", "--help"],
                          cwd=BENCHMARKS.parent, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "(default:" in done.stdout, done.stdout
    assert done.stdout.startswith("usage:")  # the help alone: no result line before it
    assert "{" not in done.stdout.splitlines()[-1]  # nor after it (results are JSON lines)

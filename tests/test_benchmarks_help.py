"""Every benchmark's `--help` answers at once, runs nothing, and shows its defaults."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

BENCHMARKS = Path(__file__).resolve().parents[1] / "benchmarks"
# The command-line benchmarks (a module with a __main__ block); the peers run in their own venvs.
CLIS = sorted(p.stem for p in BENCHMARKS.glob("*.py") if "__main__" in p.read_text())


def test_the_benchmark_list_is_what_users_run():
    assert set(CLIS) == {"atari_envs", "byte_identity", "cleanqrl_dqn", "cleanqrl_ppo",
                         "crossovers", "gpu", "minatar_pair", "probe", "purejaxrl_ppo",
                         "run_all", "seed_scaling", "simulator", "train_throughput",
                         "workload"}


@pytest.mark.parametrize("name", CLIS)
def test_help_shows_defaults_and_runs_nothing(name):
    done = subprocess.run([sys.executable, "-m", f"benchmarks.{name}", "--help"],
                          cwd=BENCHMARKS.parent, capture_output=True, text=True, timeout=60)
    assert done.returncode == 0, done.stderr
    assert "(default:" in done.stdout, done.stdout
    assert done.stdout.startswith("usage:")  # the help alone: no result line before it
    assert "{" not in done.stdout.splitlines()[-1]  # nor after it (results are JSON lines)


def test_crossover_table_marks_the_fastest_engine_and_reads_a_torn_file(tmp_path):
    """By hand: at 10 qubits pairs has the fastest forward (2 ms against 3) and blocks the
    fastest gradient (5 ms against 9); auto's pick there is registry.choose's (blocks
    from 8 qubits). A torn last line (a stopped run) and a skipped row are passed over."""
    from benchmarks.crossovers import read_rows, table

    rows = [{"qubits": 10, "seeds": 5, "batch": 32, "method": "pairs", "forward_s": 0.002,
             "grad_s": 0.009, "machine": "box"},
            {"qubits": 10, "seeds": 5, "batch": 32, "method": "blocks", "forward_s": 0.003,
             "grad_s": 0.005, "machine": "box"},
            {"qubits": 11, "seeds": 5, "batch": 32, "method": "pairs",
             "skipped": "gradient over 20 s at a smaller size"}]
    path = tmp_path / "x.jsonl"
    path.write_text("".join(json.dumps(r) + "\n" for r in rows) + '{"qubits": 12, "se')
    text = table(read_rows(path))
    line = next(x for x in text.splitlines() if x.startswith("| 5 x 32 | 10 |"))
    assert line == "| 5 x 32 | 10 | 3.00 / **5.00** | **2.00** / 9.00 | pairs / blocks | blocks |"
    assert "| 11 |" not in text and text.endswith("box")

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
                         "crossovers", "gpu", "host_threads", "minatar_pair", "probe",
                         "purejaxrl_ppo", "run_all", "seed_scaling", "simulator",
                         "train_throughput", "workload"}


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
    fastest gradient (5 ms against 9); auto's pick there is registry.choose's (host to 14
    qubits). A torn last line (a stopped run) and a skipped row are passed over."""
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
    assert line == "| 5 x 32 | 10 | 3.00 / **5.00** | **2.00** / 9.00 | pairs / blocks | host |"
    assert "| 11 |" not in text and text.endswith("box")


def test_crossovers_measure_only_the_engines_asked_for(tmp_path, monkeypatch, capsys):
    """--engines host blocks: rows for those two only, in alternating order per size
    (host first at the first size as engines_for lists it); an unknown name is refused
    with exit status 2 before anything is measured."""
    import benchmarks.crossovers as cx

    def fake(n, seeds, batch, actions, repeats, method):
        return {"qubits": n, "seeds": seeds, "batch": batch, "method": method,
                "forward_s": 0.001, "grad_s": 0.002}

    monkeypatch.setattr(cx, "bench_seeds", fake)
    out = tmp_path / "x.jsonl"
    cx.measure([10, 11], [1], out, 32, 4, 1, 20.0, 8, ["host", "blocks"])
    got = [(r["qubits"], r["method"]) for r in cx.read_rows(out)]
    first = [m for m in cx.engines_for(10, 8) if m in ("host", "blocks")]
    assert got == [(10, first[0]), (10, first[1]), (11, first[1]), (11, first[0])]
    assert cx.main(["--engines", "host", "turbo", "--out", str(tmp_path / "y.jsonl")]) == 2
    assert "unknown engine turbo" in capsys.readouterr().err
    assert not (tmp_path / "y.jsonl").exists()


def test_rounds_table_gives_the_median_ratio_of_the_same_rounds_and_its_range():
    """By hand, three rounds at 10 qubits: TFQ's gradient over qrl's in the same round is
    40/4 = 10, 33/3 = 11 and 60/5 = 12 (median 11, range [10, 12]); pairing rounds wrongly
    (qrl's round 0 with TFQ's round 2: 15) or the ratio of the medians (40/4 = 10) would
    differ. A round without its qrl row (round 3) is passed over; so is a peer's error row."""
    from benchmarks.run_all import rounds_table

    qrl = [(0, 1.0, 4.0), (1, 1.0, 3.0), (2, 2.0, 5.0)]
    tfq = [(0, 8.0, 40.0), (1, 10.0, 33.0), (2, 30.0, 60.0), (3, 1.0, 1.0)]
    rows = ([{"round": k, "qubits": 10, "method": "default", "forward_s": f / 1e3,
              "grad_s": g / 1e3, "machine": "box"} for k, f, g in qrl]
            + [{"round": k, "qubits": 10, "peer": "tfq-adjoint", "forward_s": f / 1e3,
                "grad_s": g / 1e3} for k, f, g in tfq]
            + [{"round": 0, "peer": "tfq-adjoint", "error": "boom"}])
    text = rounds_table(rows)
    line = next(x for x in text.splitlines() if x.startswith("| 10 |"))
    assert line == ("| 10 | tfq-adjoint | 3 | 1.0 / 4.0 | 10.0 / 40.0 | 10.0x [8.0, 15.0] | "
                    "11.0x [10.0, 12.0] |")
    assert text.endswith("qrl engine default; box")

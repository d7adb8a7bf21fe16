"""`python -m experiments.atari --dry-run`: one JSON line of sizes; bad names exit 2, one line."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

from experiments import atari
from experiments.atari import dry_run, parser
from qrl.models.variants import PAPER_VARIANTS

from conftest import main_exit

pytest.importorskip("ale_py")

ROOT = Path(__file__).resolve().parents[1]
ACTIONS = {"pong": 6, "breakout": 4}
KEYS = {"variant", "arch", "game", "qubits", "actions", "q_values", "encoder_params",
        "circuit_params", "head_params", "total_params"}
COUNTS = ("encoder_params", "circuit_params", "head_params")
DOC = ROOT / "docs" / "parameter_counts.md"


def report(*argv: str) -> dict:
    """dry_run() in-process, on arguments parsed as the command line would be."""
    return dry_run(parser().parse_args([*argv, "--dry-run"]))


def cli(*argv: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "experiments.atari", *argv], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


def doc_rows() -> dict[str, list[str]]:
    """The paper-arch and classical rows of docs/parameter_counts.md, by first cell."""
    text = DOC.read_text()
    paper = text.split('architecture "paper"')[1].split("## ")[0]
    classical = text.split("## Classical networks")[1]
    rows = {}
    for line in (paper + classical).splitlines():
        cells = [c.strip() for c in line.strip("|").split("|")]
        if line.startswith("|") and cells[0] not in ("variant", "network", "---"):
            rows[cells[0]] = cells
    return rows


def b_p(cell: str) -> dict[str, int]:
    """'1,234 / 5,678' -> {breakout: 1234, pong: 5678}."""
    b, p = (int(x.replace(",", "")) for x in cell.split("/"))
    return {"breakout": b, "pong": p}


# pong out of make test (CI time): the counts of both games are read from one table
@pytest.mark.parametrize("game", [pytest.param("pong", marks=pytest.mark.slow), "breakout"])
def test_dry_run_reports_every_variant(game):
    rows = doc_rows()
    for variant in (*PAPER_VARIANTS, "classical", "nature", "classical-small"):
        out = report("--variant", variant, "--game", game)
        assert set(out) == KEYS, variant
        assert (out["variant"], out["arch"], out["game"]) == (variant, "paper", game)
        assert out["actions"] == ACTIONS[game]
        assert all(isinstance(out[k], int) and out[k] >= 0 for k in COUNTS)
        assert out["total_params"] == sum(out[k] for k in COUNTS), variant
        row = rows[variant]
        if variant in PAPER_VARIANTS:
            assert out["qubits"] == int(variant[1:-1])
            assert out["q_values"] == ACTIONS[game]  # the paper arch covers every action
            assert out["encoder_params"] == int(row[2].replace(",", ""))
            assert out["circuit_params"] == b_p(row[3])[game]
            assert out["head_params"] == b_p(row[4])[game]
            assert out["total_params"] == b_p(row[5])[game]
            assert (out["head_params"] == 0) == variant.endswith("Q")
            assert out["head_params"] in (0, (out["qubits"] + 1) * out["actions"])
        else:
            assert (out["qubits"], out["circuit_params"]) == (0, 0)
            assert out["q_values"] == ACTIONS[game]
            assert out["encoder_params"] == b_p(row[1])[game]
            assert out["total_params"] == b_p(row[3])[game]


def test_dry_run_released_arch_and_options():
    out = report("--variant", "D5Q", "--game", "pong", "--arch", "released")
    assert (out["arch"], out["actions"], out["q_values"]) == ("released", 6, 5)
    assert out["circuit_params"] == 15 + 24  # QCNN and one HEA layer on 5 qubits
    scaled = report("--variant", "D10Q", "--game", "breakout", "--output-scaling")
    plain = report("--variant", "D10Q", "--game", "breakout")
    assert scaled["circuit_params"] == plain["circuit_params"] + plain["q_values"]
    assert report("--variant", "D10Q", "--game", "breakout", "--qubits", "6")["qubits"] == 6


def test_dry_run_command_line_prints_one_json_line():
    proc = cli("--variant", "D10Q", "--game", "breakout", "--dry-run")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.strip().splitlines()
    assert len(lines) == 1
    out = json.loads(lines[0])
    assert out == report("--variant", "D10Q", "--game", "breakout")
    assert (out["qubits"], out["actions"], out["q_values"]) == (10, 4, 4)


@pytest.mark.parametrize("argv,bad,names", [
    (("--variant", "D10X", "--game", "breakout"), "D10X", ("D10Q", "C15D", "classical-small")),
    (("--variant", "D10Q", "--game", "pongg"), "pongg", ("pong", "breakout")),
])
def test_unknown_names_exit_2_with_one_line_naming_the_choices(capsys, argv, bad, names):
    code, out, lines = main_exit(capsys, atari, *argv, "--dry-run")
    assert code == 2
    assert out == ""
    assert len(lines) == 1, lines
    assert lines[0].startswith("error: ") and repr(bad) in lines[0]
    assert all(name in lines[0] for name in names)
    assert not any("Traceback" in line for line in lines)

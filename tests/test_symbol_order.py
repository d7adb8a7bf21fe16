"""The symbol-order study's analysis and driver, on tiny fake run folders (hand-computed)."""

from __future__ import annotations

import json
import sys
import types
from dataclasses import asdict
from pathlib import Path

import numpy as np
import pytest

from experiments import symbol_order as cli
from qrl.analysis.symbol_order import (
    ARMS,
    TASKS,
    arm_table,
    bootstrap_diff,
    common_frames,
    contrast_table,
    draw_study,
    load_arms,
    run_scores,
    seed_score,
    trailing_means,
    truncate,
    welch_t,
)
from qrl.models.qnetwork import ModelConfig
from qrl.quantum.circuit.architectures import build_circuit


def train_records(frames, returns):
    return [{"kind": "train", "frames": f, "episode_return": r} for f, r in
            zip(frames, returns, strict=True)]


def write_run(folder: Path, arch: str, order: str, per_seed: dict[int, list[float]],
              wall: float) -> None:
    """A run folder as the CartPole experiment writes it: config, metrics, results."""
    (folder / "metrics").mkdir(parents=True)
    config = {"env": {"name": "CartPole-v1"}, "variant": "D5D",
              "model": {"variant": "D5D", "arch": arch, "symbol_order": order},
              "agent": {"target_update": "hard"}, "total_frames": 1000}
    (folder / "config.json").write_text(json.dumps(config))
    for seed, returns in per_seed.items():
        frames = [10 * (k + 1) for k in range(len(returns))]
        lines = [json.dumps(r) for r in train_records(frames, returns)]
        lines.insert(1, json.dumps({"kind": "eval", "frames": 15, "episode_return": 999.0}))
        (folder / "metrics" / f"seed{seed}.jsonl").write_text("\n".join(lines) + "\n")
    (folder / "results.json").write_text(json.dumps({"finished": True, "wall_s": wall}))


def test_trailing_means_full_windows_only():
    assert trailing_means(np.array([1.0, 2, 3, 4, 5]), 3).tolist() == [2.0, 3.0, 4.0]
    assert trailing_means(np.array([1.0, 2]), 3).size == 0


def test_seed_score_by_hand():
    # 3-episode means: (0+3+6)/3 = 3, (3+6+9)/3 = 6, (6+9+0)/3 = 5; the first mean >= 5
    # ends at episode 4, which ended at frame 40.
    recs = train_records([10, 20, 30, 40, 50], [0.0, 3, 6, 9, 0])
    recs.insert(2, {"kind": "eval", "frames": 25, "episode_return": 500.0})
    s = seed_score(0, recs, solve=5.0, window=3)
    assert (s.episodes, s.best100, s.last100, s.solved_at) == (5, 6.0, 5.0, 40.0)
    assert seed_score(0, recs, solve=7.0, window=3).solved_at is None
    assert seed_score(0, recs[:2], solve=None, window=3) is None


def test_default_window_is_100_episodes():
    # returns 1..150: the last 100 are 51..150, mean 100.5; rising, so best = last.
    s = seed_score(0, train_records(list(range(1, 151)), [float(k) for k in range(1, 151)]),
                   solve=100.0)
    assert (s.best100, s.last100) == (100.5, 100.5)
    assert s.solved_at == 150.0  # the window 51..150 is the first whose mean reaches 100


def test_bootstrap_and_welch_by_hand():
    assert bootstrap_diff([1.0, 1, 1], [0.0, 0, 0]) == (1.0, 1.0, 1.0)
    # a's resampled means are 0, 1, 2 with chances 1/4, 1/2, 1/4: the 95% interval is [0, 2]
    d, lo, hi = bootstrap_diff([0.0, 2.0], [0.0])
    assert (d, lo, hi) == (1.0, 0.0, 2.0)
    t, df = welch_t([1.0, 2, 3], [4.0, 5, 6])   # means 2, 5; variances 1, 1; n = 3
    assert t == pytest.approx(-3.0 / np.sqrt(2.0 / 3.0))
    assert df == pytest.approx(4.0)
    with pytest.raises(ValueError):
        welch_t([1.0], [2.0, 3.0])


@pytest.fixture
def study_root(tmp_path: Path) -> Path:
    # window 100: seed returns constant, so best = last = that constant
    write_run(tmp_path / "cartpole-released-tfq", "released", "tfq_sorted",
              {0: [100.0] * 120, 1: [140.0] * 120}, 300.0)
    write_run(tmp_path / "cartpole-released-circuit", "released", "circuit",
              {0: [150.0] * 110, 1: [200.0] * 110}, 310.0)
    write_run(tmp_path / "cartpole-paper", "paper", "circuit",
              {0: [50.0] * 100 + [250.0] * 100}, 320.0)
    return tmp_path


def test_arms_are_told_apart(study_root: Path):
    runs = load_arms(study_root, "cartpole")
    assert list(runs) == [a.name for a in ARMS]
    paper = run_scores(runs["paper"], 195.0)
    # 100-episode means of 50x100 then 250x100: first >= 195 when 100 - k fifties remain
    # with 50 (100 - k) + 250 k >= 19500 -> k = 73, the episode 173 ended at frame 1730
    assert [asdict(s) for s in paper] == [
        {"seed": 0, "episodes": 200, "best100": 250.0, "last100": 250.0, "solved_at": 1730.0}]


def test_tables_by_hand(study_root: Path):
    runs = load_arms(study_root, "cartpole")
    table = arm_table(TASKS["cartpole"], runs).splitlines()
    assert table[2] == ("| released-tfq | 2 | 1,200 | 300 s | 100.0, 140.0 | 120.0 | "
                        "100.0, 140.0 | 120.0 | no, no (0 of 2) |")
    assert table[3] == ("| released-circuit | 2 | 1,100 | 310 s | 150.0, 200.0 | 175.0 | "
                        "150.0, 200.0 | 175.0 | no, 1,000 (1 of 2) |")
    contrast = contrast_table(TASKS["cartpole"], runs).splitlines()
    # tfq - circuit: seed means 120 and 175 -> -55; Welch: variances 800 and 1250, n = 2
    t = -55.0 / np.sqrt(800 / 2 + 1250 / 2)
    assert contrast[2].startswith("| released-tfq - released-circuit | best 100 | -55.0 | ")
    assert f"| {t:.2f} (" in contrast[2]


def test_figure_draws_three_arms(study_root: Path, tmp_path: Path):
    out = draw_study(TASKS["cartpole"], load_arms(study_root, "cartpole"), tmp_path / "f.png")
    assert out.stat().st_size > 10_000


def test_tfq_sorted_moves_encoder_outputs_onto_trainable_gates():
    """At 5 qubits, 4 of the 39 weights of the released circuit are fed by the encoder."""
    c = build_circuit("released", 5, 2, "D", symbol_order="tfq_sorted")
    trainable = [s for layer in c.layers if layer.name != "encoding"
                 for row in layer.slots for s in row]
    assert (c.n_inputs, c.n_weights) == (48, 39)
    assert len({s for s in trainable if s < c.n_inputs}) == 4


def test_train_sets_the_symbol_order_through_the_experiment(tmp_path, monkeypatch):
    """The arm reaches the experiment's own ModelConfig, and a wrong saved config is refused."""
    fake = types.ModuleType("fake_experiment")
    fake.ModelConfig = ModelConfig

    def parser():
        import argparse
        p = argparse.ArgumentParser()
        p.add_argument("--variant")
        p.add_argument("--arch")
        p.add_argument("--out", type=Path)
        return p

    def main():
        args = parser().parse_args(sys.argv[1:])
        model = fake.ModelConfig(variant=args.variant, arch=args.arch)
        args.out.mkdir(parents=True)
        (args.out / "config.json").write_text(json.dumps({"model": asdict(model)}))
        return 0

    fake.parser, fake.main = parser, main
    monkeypatch.setitem(sys.modules, "fake_experiment", fake)
    task = TASKS["cartpole"]
    monkeypatch.setitem(TASKS, "fake", type(task)("fake", "fake_experiment", "D5D", "t", None))
    monkeypatch.setattr(sys, "argv", list(sys.argv))
    assert cli.train("fake", "released-tfq", tmp_path, []) == 0
    saved = json.loads((tmp_path / "fake-released-tfq" / "config.json").read_text())
    assert (saved["model"]["arch"], saved["model"]["symbol_order"]) == ("released", "tfq_sorted")
    note = json.loads((tmp_path / "fake-released-tfq" / "study.json").read_text())
    (session,) = note["sessions"]
    assert session["start"]["commit"] == session["end"]["commit"]
    # an experiment that builds its model config some other way is caught
    def deaf_main():
        args = parser().parse_args(sys.argv[1:])
        args.out.mkdir(parents=True)
        model = ModelConfig(variant=args.variant, arch=args.arch)
        (args.out / "config.json").write_text(json.dumps({"model": asdict(model)}))
        return 0

    fake.main = deaf_main
    with pytest.raises(RuntimeError, match="symbol order 'circuit'"):
        cli.train("fake", "released-tfq", tmp_path / "second", [])


def test_truncate_cuts_every_arm_at_the_common_frames(study_root: Path):
    runs = load_arms(study_root, "cartpole")
    # the circuit arm's 110 episodes end at frame 1100, before the others' 1200 and 2000
    assert common_frames(runs) == 1100.0
    paper = truncate(runs["paper"], 1100.0)
    # 110 episodes kept (the eval record at frame 15 too): the last 100 are 90 x 50, 10 x 250
    assert [len(r) for r in paper.metrics.values()] == [111]
    (score,) = run_scores(paper, 195.0)
    assert (score.episodes, score.last100, score.best100) == (110, 70.0, 70.0)
    assert score.solved_at is None


def test_cartpole_and_minatar_clis_take_the_symbol_order(monkeypatch, capsys, tmp_path):
    """`--symbol-order` reaches the run config of both experiments (the study passes it)."""
    import sys

    import qrl.train.runner as runner
    from experiments import cartpole, minatar
    from experiments._cli import guarded

    args = cartpole.parser().parse_args(["--arch", "released", "--symbol-order", "tfq_sorted"])
    assert cartpole.config_from_args(args).model.symbol_order == "tfq_sorted"
    assert cartpole.config_from_args(cartpole.parser().parse_args([])).model.symbol_order \
        == "circuit"
    seen = {}
    monkeypatch.setattr(runner, "run", lambda config, out, resume=False, **kw: seen.update(
        config=config) or {"finished": True})
    monkeypatch.setattr(sys, "argv", ["minatar", "--arch", "released", "--symbol-order",
                                      "tfq_sorted", "--out", str(tmp_path / "m")])
    with pytest.raises(SystemExit) as done:
        guarded(minatar.main)
    assert done.value.code == 0 and seen["config"].model.symbol_order == "tfq_sorted"

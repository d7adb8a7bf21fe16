"""The what-makes-it-learn study: its arms, its rliable aggregates (against hand-computed
numbers) and its command line."""

import json
import subprocess
import sys

import numpy as np
import pytest

from qrl.analysis.study_arms import ARMS, CARTPOLE_ARMS, MINATAR_ARMS, MINATAR_GAMES, select
from qrl.analysis.study_report import (
    ArmRun,
    best_lr,
    cartpole_table,
    load_arm,
    minatar_normalised,
    minatar_tables,
    rewrite,
)
from qrl.errors import ConfigError


def test_every_arm_has_the_same_budget_and_a_unique_folder():
    assert len({a.name for a in ARMS}) == len(ARMS)
    for arm in CARTPOLE_ARMS:
        argv = arm.argv()
        lrs = ("3e-3", "1e-2", "3e-2") if arm.name.endswith("-hi") else ("1e-3", "3e-4", "1e-4")
        assert argv[-7:] == ("--seeds", "5", "--lr", *lrs, "--no-tensorboard")
    for arm in MINATAR_ARMS:
        assert arm.argv()[:2] == ("--game", arm.game)
        assert arm.argv()[-5:] == ("--seeds", "3", "--steps", "200000", "--no-tensorboard")
    # every game has its hybrid arms, the classical network of the hybrids' size and minatar
    for game in MINATAR_GAMES:
        sizes = {a.size for a in MINATAR_ARMS if a.game == game}
        assert sizes == {"hybrid", "classical-small", "classical"}


def test_select_groups_and_refuses_unknown_names():
    assert select(None) == ARMS
    assert {a.env for a in select(["cartpole"])} == {"cartpole"}
    assert [a.name for a in select(["freeway", "d5d"])] == [
        "d5d", *(a.name for a in MINATAR_ARMS if a.game == "freeway")]
    with pytest.raises(ValueError, match="unknown arm 'pong'.*d5d"):
        select(["pong"])


def _cartpole_folder(root, name, lrs, last100, solved):
    folder = root / name
    (folder / "metrics").mkdir(parents=True)
    seeds = len(last100) // len(lrs)
    grid = [{"pair": k, "lr": lrs[k // seeds], "seed": k % seeds} for k in range(len(last100))]
    (folder / "config.json").write_text(json.dumps({"grid": grid, "seeds": seeds}))
    (folder / "results.json").write_text(json.dumps({
        "finished": True, "mean_last100_return": last100, "solved_at_frames": solved,
        "final_eval_return": [float(k) for k in range(len(last100))], "wall_s": 12.0}))
    for k in range(len(last100)):
        records = [{"kind": "train", "frames": 10 * i, "episode_return": float(i)}
                   for i in range(1, 13)]
        (folder / "metrics" / f"seed{k}.jsonl").write_text(
            "\n".join(json.dumps(r) for r in records) + "\n")
    return folder


def test_cartpole_table_iqm_and_mean_by_hand(tmp_path):
    """IQM of 5 runs drops the lowest and highest: (20 + 30 + 40) / 3 = 30; mean 220."""
    arm = next(a for a in CARTPOLE_ARMS if a.name == "d5d")
    _cartpole_folder(tmp_path, "d5d", [1e-3, 1e-4], [10, 20, 30, 40, 1000, 5, 5, 5, 5, 5],
                     [None, None, None, None, 50_000, None, None, None, None, None])
    run = load_arm(tmp_path, arm, count_params=False)
    assert isinstance(run, ArmRun)
    assert list(run.scores) == ["1e-3", "1e-4"]
    np.testing.assert_array_equal(run.scores["1e-3"], [10, 20, 30, 40, 1000])
    assert run.random_play == pytest.approx(5.5)  # mean of episodes 1..10
    np.testing.assert_array_equal(run.final_eval["1e-4"], [5, 6, 7, 8, 9])  # pairs 5..9
    table, scores, (point, ci) = cartpole_table([run], {"d5d": 99.0}, reps=300)
    assert point["d5d @ 1e-3"] == pytest.approx([30.0, 220.0])
    lo, hi = ci["d5d @ 1e-3"]
    assert lo[0] <= 30 <= hi[0] and lo[1] <= 220 <= hi[1] and hi[1] > lo[1]
    assert "| 1e-3 | 1 of 5 (50k) | 30 [" in table and "| 220 [" in table
    assert "99 s / 12 s" in table
    assert best_lr(run) == "1e-3"


def test_an_unfinished_or_mismatched_arm_is_named_not_read(tmp_path):
    arm = next(a for a in CARTPOLE_ARMS if a.name == "d5q")
    assert load_arm(tmp_path, arm, count_params=False) == "not run"
    folder = _cartpole_folder(tmp_path, "d5q", [1e-3], [1, 2, 3], [None, None, None])
    results = json.loads((folder / "results.json").read_text())
    results["mean_last100_return"] = [1, 2]
    (folder / "results.json").write_text(json.dumps(results))
    assert "does not match" in load_arm(tmp_path, arm, count_params=False)


def _minatar_run(game, key, scores, random_play):
    arm = next(a for a in MINATAR_ARMS if a.game == game and a.name.endswith(f"-{key}"))
    return ArmRun(arm, {"default": np.asarray(scores, float)}, {"default": [None] * 3},
                  random_play, 10.0, "abc1234", 1000)


def test_minatar_scores_are_normalised_to_random_and_the_classical_network():
    runs = []
    for i, game in enumerate(MINATAR_GAMES):
        base = 1.0 + i  # random play differs per game
        runs += [_minatar_run(game, "minatar", [base + 2, base + 4, base + 6], base),
                 _minatar_run(game, "minatar-small", [base + 4] * 3, base),
                 _minatar_run(game, "C5D", [base + 1, base + 2, base + 3], base)]
    scores, refs = minatar_normalised(runs)
    assert refs["breakout"] == (1.0, 5.0) and refs["freeway"] == (3.0, 7.0)
    # C5D: (base + j - base) / 4 for j = 1, 2, 3, every game alike
    np.testing.assert_allclose(scores["C5D"], np.tile([[0.25], [0.5], [0.75]], (1, 3)))
    np.testing.assert_allclose(scores["minatar-small"], np.ones((3, 3)))
    assert scores["minatar"].shape == (3, 3)
    table, _, (point, _) = minatar_tables(runs, {}, reps=300)
    assert point["C5D"][1] == pytest.approx(0.5)
    # every C5D run is below every minatar-small run: P(C5D beats minatar-small) = 0
    row = next(line for line in table.splitlines() if line.startswith("| C5D |"))
    assert row.endswith("| 0.00 [0.00, 0.00] |")


def test_a_variant_missing_a_game_is_left_out_of_the_aggregate():
    runs = [_minatar_run(g, k, [2.0] * 3, 1.0) for g in MINATAR_GAMES
            for k in ("minatar", "minatar-small")]
    runs.append(_minatar_run("breakout", "C5Q", [3.0] * 3, 1.0))
    scores, _ = minatar_normalised(runs)
    assert "C5Q" not in scores and "minatar-small" in scores


def test_rewrite_replaces_only_between_markers():
    text = "a\n<!-- study:x -->\nold\n<!-- /study:x -->\nb\n"
    assert rewrite(text, "x", "new") == "a\n<!-- study:x -->\nnew\n<!-- /study:x -->\nb\n"
    with pytest.raises(ConfigError, match="study:y"):
        rewrite(text, "y", "new")


@pytest.mark.parametrize("argv, message", [
    (["run", "--only", "pong"], "unknown arm 'pong'"),
    (["report", "--root", "no-such-folder"], "no study folder"),
])
def test_cli_bad_input_is_one_line_and_exit_2(argv, message):
    proc = subprocess.run([sys.executable, "-m", "experiments.study", *argv],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr.strip().count("\n") == 0 and message in proc.stderr

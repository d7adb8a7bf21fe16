"""The studies: their arms, the runner (a root that is data, claims, Ctrl-C), the summaries
and the reports from them (rliable aggregates and sample complexity against hand-computed
numbers) and the command line."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from experiments import study as runner
from qrl.analysis.study_arms import (
    ARMS,
    CARTPOLE_ARMS,
    MINATAR_ARMS,
    MINATAR_GAMES,
    STUDIES,
    Arm,
    Study,
    select,
)
from qrl.analysis.study_report import (
    ArmRun,
    best_lr,
    cartpole_table,
    load_arm,
    minatar_normalised,
    minatar_tables,
    rewrite,
)
from qrl.analysis.study_summary import (
    read_summary,
    summarize_folder,
    write_summary,
)
from qrl.errors import ConfigError

from conftest import main_exit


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
def test_cli_bad_input_is_one_line_and_exit_2(capsys, tmp_path, monkeypatch, argv, message):
    monkeypatch.chdir(tmp_path)  # where the default --root would be made
    code, _, err = main_exit(capsys, runner, *argv)
    assert code == 2
    assert len(err) == 1 and message in err[0], err
    assert list(tmp_path.iterdir()) == []


# --- the runner treats its root as data (issue 43 item 3) ---------------------------------



REPO = Path(__file__).resolve().parents[1]
HELP_ARM = Arm("tiny", "cartpole", "tiny", ("--help",), budget=("--no-tensorboard",))


@pytest.fixture
def tiny_study(monkeypatch):
    """A one-arm study whose command ends at once (`--help`)."""
    monkeypatch.setitem(STUDIES, "tiny", Study("tiny", (HELP_ARM,)))
    return "tiny"


@pytest.mark.parametrize("plant", ["walls.jsonl", "machine.json", "logs/tiny.err", "logs"])
def test_links_under_the_root_are_refused_and_their_targets_unwritten(tmp_path, tiny_study,
                                                                      plant):
    root, outside = tmp_path / "root", tmp_path / "outside"
    (root / "logs").mkdir(parents=True)
    outside.mkdir()
    target = outside / "target"
    if plant == "machine.json":  # dangling: the old runner created its target
        (root / plant).symlink_to(target)
    elif plant == "logs":
        (root / "logs").rmdir()
        (root / "logs").symlink_to(outside, target_is_directory=True)
    else:
        target.write_text("outside\n")
        (root / plant).symlink_to(target)
    before = sorted((p.name, p.read_bytes()) for p in outside.iterdir())
    with pytest.raises(ConfigError, match="link"):
        runner.main(["run", "--study", tiny_study, "--root", str(root),
                     "--data", str(tmp_path / "data")])
    assert sorted((p.name, p.read_bytes()) for p in outside.iterdir()) == before


class _FakeChild:
    pid = 0

    def __init__(self, rc=0, fail=None):
        self.rc, self.fail, self.killed = rc, fail, False

    def wait(self):
        if self.fail and not self.killed:
            raise self.fail
        return self.rc

    def poll(self):
        return None if self.fail and not self.killed else self.rc


def _walls(root):
    path = root / "walls.jsonl"
    return [json.loads(line) for line in path.read_text().splitlines()] if path.exists() else []


def test_an_arm_finished_while_waiting_for_its_claim_is_not_run_again(tmp_path, monkeypatch):
    """Runner A finishes the arm (results.json, an rc=0 record) just before runner B takes
    the claim: B must read the arm's state after claiming and skip it."""
    root = tmp_path / "root"
    (root / "logs").mkdir(parents=True)
    arm = next(a for a in CARTPOLE_ARMS if a.name == "d5d")
    _cartpole_folder(root, "d5d", ["1e-3"], [1.0, 2.0], [None, None])
    (root / "d5d" / "results.json").unlink()  # unfinished when B looks first
    (root / "d5d" / "checkpoints").mkdir()
    real_claim, launched = runner._claim, []

    def claim_after_a_finishes(root_, arm_):
        results = {"finished": True, "mean_last100_return": [1.0, 2.0],
                   "solved_at_frames": [None, None], "wall_s": 1.0}
        (root / "d5d" / "results.json").write_text(json.dumps(results))
        (root / "walls.jsonl").write_text(json.dumps({"arm": "d5d", "rc": 0, "wall_s": 1.0})
                                          + "\n")
        return real_claim(root_, arm_)

    monkeypatch.setattr(runner, "_claim", claim_after_a_finishes)
    monkeypatch.setattr(runner, "_launch", lambda *a: launched.append(a) or _FakeChild(0))
    monkeypatch.setattr(runner, "commit", lambda: "abc")
    said = runner.run_arm(root, arm, runner.Signals())
    assert said == "finished already" and not launched
    assert [r["rc"] for r in _walls(root)] == [0]


def test_the_wall_is_recorded_when_the_runner_fails_mid_arm(tmp_path, monkeypatch):
    root = tmp_path / "root"
    (root / "logs").mkdir(parents=True)
    child = _FakeChild(rc=130, fail=RuntimeError("the runner broke"))
    sent = []

    def killpg(pid, sig):
        sent.append(sig)
        child.killed = True

    monkeypatch.setattr(runner, "_launch", lambda *a: child)
    monkeypatch.setattr(runner.os, "killpg", killpg)
    monkeypatch.setattr(runner, "commit", lambda: "abc")
    with pytest.raises(RuntimeError, match="the runner broke"):
        runner.run_arm(root, HELP_ARM, runner.Signals())
    assert sent == [signal.SIGINT]  # the arm is asked to save and stop, then waited for
    [record] = _walls(root)
    assert record["arm"] == "tiny" and record["rc"] == 130


@pytest.mark.parametrize("make, message", [
    (lambda tmp: (tmp / "file").write_text("x") and tmp / "file", "is not a folder"),
    (lambda tmp: Path("/proc/qrl-no-such/x"), "cannot create --root"),
])
def test_a_bad_root_is_one_line_and_exit_2(capsys, tmp_path, make, message):
    root = make(tmp_path)
    code, _, err = main_exit(capsys, runner, "run", "--root", root, "--only", "d5d")
    assert code == 2, err
    assert len(err) == 1 and message in err[0], err


_DRIVER = """
import sys
from qrl.analysis import study_arms as s
s.STUDIES["tiny"] = s.Study("tiny", (s.Arm("tiny", "cartpole", "tiny", ("--variant", "mlp"),
    budget=("--seeds", "1", "--steps", "300000", "--chunk", "500", "--no-tensorboard")),))
from experiments._cli import guarded
from experiments.study import main
guarded(lambda: main(sys.argv[1:]))
"""


@pytest.mark.slow
def test_ctrl_c_lets_the_training_arm_save_then_stops_in_one_line(tmp_path):
    """The terminal's Ctrl-C goes to the runner's process group: the arm (its own session)
    gets it once from the runner, checkpoints and stops; the runner records its wall and
    exits 130 with one line."""
    from qrl.train.checkpoint import Checkpoints

    root = tmp_path / "root"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    proc = subprocess.Popen([sys.executable, "-c", _DRIVER, "run", "--study", "tiny",
                             "--root", str(root), "--data", str(tmp_path / "data")],
                            cwd=REPO, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)
    metrics = root / "tiny" / "metrics" / "seed0.jsonl"
    deadline = time.monotonic() + 240
    while time.monotonic() < deadline and proc.poll() is None:
        if metrics.exists() and metrics.read_text().count('"train"') > 20:
            break
        time.sleep(0.5)
    assert proc.poll() is None, proc.communicate()
    os.killpg(proc.pid, signal.SIGINT)  # what the terminal does on Ctrl-C
    out, err = proc.communicate(timeout=240)
    assert proc.returncode == 130, err
    assert "Traceback" not in err
    assert err.strip().count("\n") == 0 and err.startswith("interrupted (SIGINT)"), err
    [record] = _walls(root)
    assert record["arm"] == "tiny" and record["rc"] == 130 and record["interrupted"]
    checkpoints = Checkpoints(root / "tiny" / "checkpoints")
    step = checkpoints.latest()
    assert step is not None
    checkpoints.verify(step)
    checkpoints.close()
    assert not [p for p in (root / "tiny").rglob("*") if "tmp" in p.name]


_TINY_DRIVER = _DRIVER.replace('"300000", "--chunk", "500"', '"2000"').replace(
    '"--seeds", "1"', '"--seeds", "2"')


@pytest.mark.slow
def test_two_runners_share_a_root_then_report_from_the_summary_alone(tmp_path):
    """Two `run` processes started together on one root: the arm trains once (one rc=0
    record), its summary is written, a third `run` finds it finished, and the report drawn
    from the summary alone (the run folder deleted) shows its seeds."""
    import shutil

    from qrl.analysis.study_report import write_report

    root, data = tmp_path / "root", tmp_path / "data"
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    argv = [sys.executable, "-c", _TINY_DRIVER, "run", "--study", "tiny", "--root", str(root),
            "--data", str(data)]
    procs = [subprocess.Popen(argv, cwd=REPO, env=env, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True) for _ in range(2)]
    outs = [p.communicate(timeout=400) for p in procs]
    assert [p.returncode for p in procs] == [0, 0], outs
    said = " ".join(out for out, _ in outs)
    assert "claimed by another run" in said or "finished already" in said
    third = subprocess.run(argv, cwd=REPO, env=env, capture_output=True, text=True)
    assert "tiny: finished already" in third.stdout
    assert [r["rc"] for r in _walls(root)] == [0]
    summary = read_summary(data, "tiny")
    assert summary is not None and [r["seed"] for r in summary["runs"]] == [0, 1]
    results = json.loads((root / "tiny" / "results.json").read_text())
    assert [r["last100"] for r in summary["runs"]] == pytest.approx(
        results["mean_last100_return"], abs=1e-3)
    shutil.rmtree(root)
    page = tmp_path / "page.md"
    page.write_text(PAGE)
    arm = Arm("tiny", "cartpole", "tiny mlp", ("--variant", "mlp"), lrs=("1e-3",))
    write_report(Study("tiny", (arm,)), (arm,), data, page, tmp_path / "figures", {}, None,
                 reps=300)
    per_seed = ", ".join(f"{v:.0f}" for v in results["mean_last100_return"])
    assert f"| {per_seed} |" in page.read_text()


# --- summaries: results that outlive a machine (issue 42 item 6) ---------------------------



def _reaching_folder(root, name="d5d"):
    """A finished 2-seed run whose seed 0 returns 100, 200, ..., 1200 at frames 10, 20, ...:
    its 100-episode mean after episode n is 50 (n + 1), so it reaches 195 at episode 3
    (frames 30) and 475 at episode 9 (frames 90); seed 1 returns 1 .. 12 (never)."""
    folder = _cartpole_folder(root, name, [1e-3], [250.0, 6.5], [30, None])
    for k, scale in ((0, 100.0), (1, 1.0)):
        records = [{"kind": "train", "frames": 10 * i, "episode_return": scale * i}
                   for i in range(1, 13)]
        (folder / "metrics" / f"seed{k}.jsonl").write_text(
            "\n".join(json.dumps(r) for r in records) + "\n")
    config = json.loads((folder / "config.json").read_text())
    (folder / "config.json").write_text(json.dumps({**config, "total_frames": 120}))
    return folder


def test_a_summary_holds_reach_steps_by_hand_and_reads_back(tmp_path):
    arm = next(a for a in CARTPOLE_ARMS if a.name == "d5d")
    folder = _reaching_folder(tmp_path)
    path = write_summary(folder, arm, tmp_path / "data", process_wall=99.0, machine="box",
                         count_params=False)
    assert path == tmp_path / "data" / "d5d.json"
    summary = read_summary(tmp_path / "data", "d5d")
    assert summary == summarize_folder(folder, arm, 99.0, "box", count_params=False)
    runs = summary["runs"]
    assert [r["reach"] for r in runs] == [[30, 90], [None, None]]
    assert [r["seed"] for r in runs] == [0, 1] and runs[0]["lr"] == "1e-3"
    assert runs[0]["first10"] == pytest.approx(550.0)  # mean of 100 .. 1000
    assert len(summary["marks"]) == len(runs[0]["curve"]) and summary["marks"][-1] == 120
    # the 100-episode mean at the last mark: the mean of all 12 episodes
    assert runs[1]["curve"][-1] == pytest.approx(6.5)
    assert summary["process_wall_s"] == 99.0 and summary["machine"] == "box"


@pytest.mark.parametrize("spoil", ["nan", "type", "length", "big", "link", "truncated"])
def test_a_bad_summary_is_one_warning_line_and_skipped(tmp_path, capsys, spoil):
    arm = next(a for a in CARTPOLE_ARMS if a.name == "d5d")
    data = tmp_path / "data"
    path = write_summary(_reaching_folder(tmp_path), arm, data, count_params=False)
    summary = json.loads(path.read_text())
    if spoil == "nan":
        summary["runs"][0]["curve"][3] = float("nan")
    elif spoil == "type":
        summary["runs"][1]["last100"] = "250"
    elif spoil == "length":
        summary["runs"][0]["reach"] = [30]
    text = json.dumps(summary)
    if spoil == "big":
        text = text[:-1] + ', "pad": "' + "x" * 9_000_000 + '"}'
    if spoil == "truncated":
        text = text[:len(text) // 2]
    path.write_text(text)
    if spoil == "link":
        (tmp_path / "elsewhere.json").write_text(json.dumps(summary))
        path.unlink()
        path.symlink_to(tmp_path / "elsewhere.json")
    capsys.readouterr()
    assert read_summary(data, "d5d") is None
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith("warning: skipped the summary")


def test_summarize_writes_the_finished_arms_and_names_the_others(tmp_path, capsys):
    root, data = tmp_path / "root", tmp_path / "data"
    _reaching_folder(root)
    (root / "d5q" / "checkpoints").mkdir(parents=True)  # interrupted
    assert runner.main(["summarize", "--root", str(root), "--only", "d5d", "d5q",
                        "--data", str(data)]) == 0
    out = capsys.readouterr().out
    assert f"wrote {data / 'd5d.json'}" in out and "d5q: not finished, no summary" in out
    assert read_summary(data, "d5d")["params"] is None  # the fake config builds no model
    assert sorted(p.name for p in data.iterdir()) == ["d5d.json"]


PAGE = """# page
<!-- study:commands -->
<!-- /study:commands -->
<!-- study:cartpole -->
old cartpole table
<!-- /study:cartpole -->
<!-- study:minatar -->
old minatar table
<!-- /study:minatar -->
"""


def test_report_from_summaries_alone_redraws_the_table(tmp_path):
    """The table drawn from the summaries, after the run folder is gone, is the one drawn
    from the run folder itself."""
    from qrl.analysis.study_report import write_report

    study = STUDIES["what-makes-it-learn"]
    arm = next(a for a in CARTPOLE_ARMS if a.name == "d5d")
    root, data = tmp_path / "root", tmp_path / "data"
    _cartpole_folder(root, "d5d", [1e-3, 1e-4], [10, 20, 30, 40, 1000, 5, 5, 5, 5, 5],
                     [None, None, None, None, 50_000, None, None, None, None, None])
    expected, _, _ = cartpole_table([load_arm(root, arm, count_params=False)], {"d5d": 7.0},
                                    reps=300)
    write_summary(root / "d5d", arm, data, process_wall=7.0, count_params=False)
    import shutil

    shutil.rmtree(root)
    page = tmp_path / "page.md"
    page.write_text(PAGE)
    write_report(study, (arm,), data, page, tmp_path / "figures", {}, None, reps=300)
    text = page.read_text()
    assert expected in text and "old cartpole table" not in text
    assert "old minatar table" in text  # no MinAtar summary: left as it is
    assert "| `mn-freeway-minatar` |" in text  # the commands table lists every arm
    assert (tmp_path / "figures" / "what-makes-it-learn-cartpole.png").is_file()


def test_report_without_data_keeps_the_pages_tables(tmp_path):
    """what-makes-it-learn.md's run folders are lost: a report with no summaries must leave
    its tables as they are."""
    from qrl.analysis.study_report import write_report

    page = tmp_path / "page.md"
    source = (REPO / "docs" / "results" / "what-makes-it-learn.md").read_text()
    page.write_text(source)
    study = STUDIES["what-makes-it-learn"]
    write_report(study, study.arms, tmp_path / "no-data", page, tmp_path / "figures", {},
                 None, reps=300)
    assert page.read_text() == source


# --- the answers-that-hold study --------------------------------------------------------------

HOLD = STUDIES["answers-that-hold"]


def test_answers_that_hold_arms_split_100_seeds_into_parts():
    groups = {}
    for arm in HOLD.cartpole:
        argv = arm.argv()
        i = argv.index("--seeds")
        seeds, base = int(argv[i + 1]), int(argv[argv.index("--seed") + 1])
        assert argv[argv.index("--steps") + 1] == "200000"
        assert argv[argv.index("--eval-every") + 1] == "10000"
        if arm.key.startswith("pqc"):  # each protocol's own rates
            assert "--lr" not in argv and arm.lrs == ()
        else:
            assert argv[argv.index("--lr") + 1] == arm.lrs[0] and len(arm.lrs) == 1
        groups.setdefault(arm.key, set()).update(range(base, base + seeds))
    assert len(groups) == 8 and all(s == set(range(100)) for s in groups.values())
    lrs = {a.key: a.lrs for a in HOLD.cartpole}
    assert lrs["d5d-1e-3"] == ("1e-3",) and lrs["mlp-3e-4"] == ("3e-4",)
    pqc = [a.argv() for a in HOLD.cartpole if a.key == "pqc-cleanqrl"]
    assert all("--protocol" in argv and "cleanqrl" in argv for argv in pqc)
    assert {(a.game, a.name.split("-", 2)[2]) for a in HOLD.minatar} == {
        (g, k) for g in MINATAR_GAMES for k in ("reupload", "minatar-small")}
    for arm in HOLD.minatar:
        argv = arm.argv()
        assert argv[argv.index("--lr") + 1:argv.index("--lr") + 3] == ("1e-3", "3e-3")
        assert argv[argv.index("--seeds") + 1] == "5"
    assert [a.name for a in HOLD.select(["mlp-3e-4"])] == [
        f"mlp-3e-4-s{b}" for b in (0, 25, 50, 75)]
    with pytest.raises(ValueError, match="in study answers-that-hold"):
        HOLD.select(["d5d"])


def _hold_summary(arm, last100, reach):
    return {"format": 1, "arm": arm.name, "group": arm.key, "env": "cartpole", "game": None,
            "command": arm.command(), "commit": "abc1234", "machine": "box",
            "process_wall_s": 1.0, "training_wall_s": 1.0, "params": 10,
            "target_steps": 200_000.0, "window": 100, "thresholds": [195.0, 475.0],
            "marks": [100_000.0, 200_000.0],
            "runs": [{"seed": arm.budget.index("--seed") + k,
                      "lr": arm.lrs[0] if arm.lrs else "default",
                      "curve": [1.0, v], "reach": list(r), "last100": v, "final_eval": v,
                      "solved_at": None, "first10": 20.0, "episodes": 100}
                     for k, (v, r) in enumerate(zip(last100, reach, strict=True))]}


def test_answers_that_hold_report_from_summaries(tmp_path, monkeypatch):
    """Two arms of 8 runs (two parts of 4 each): d5d-3e-3 reaches 195 in every run at
    10k-17k steps and 475 in half; d5d-1e-3 reaches 195 in 2 runs at 190k, 200k and 475
    never. By hand: at delta 0.5 d5d-3e-3 needs the 4th smallest, 13k; at 0.9 the 8th,
    17k; d5d-1e-3 never gets 4 runs to 195."""
    from qrl.analysis.study_report import write_report

    data = tmp_path / "data"
    data.mkdir()
    fast = [a for a in HOLD.cartpole if a.key == "d5d-3e-3"][:2]
    slow = [a for a in HOLD.cartpole if a.key == "d5d-1e-3"][:2]
    for i, arm in enumerate(fast):
        reach = [(10_000 + 1000 * (4 * i + k), 100_000 if k < 2 else None) for k in range(4)]
        (data / f"{arm.name}.json").write_text(json.dumps(_hold_summary(
            arm, [480.0 + k for k in range(4)], reach)))
    for i, arm in enumerate(slow):
        reach = [(190_000 + 10_000 * i if k == 0 else None, None) for k in range(4)]
        (data / f"{arm.name}.json").write_text(json.dumps(_hold_summary(
            arm, [20.0 + k for k in range(4)], reach)))
    page = tmp_path / "page.md"
    page.write_text((REPO / "docs" / "results" / "answers-that-hold.md").read_text())
    minatar_arms = tuple(a for a in HOLD.arms if a.env == "minatar")  # no summary here
    write_report(HOLD, (*fast, *slow, *minatar_arms), data, page, tmp_path / "figures", {},
                 None, deltas=(0.5, 0.9), reps=300)
    text = page.read_text()
    rows = {line.split(" | ")[0]: line for line in text.splitlines() if line.startswith("| D5D")}
    assert rows["| D5D at 3e-3"].startswith("| D5D at 3e-3 | 8 | 8 of 8 | 13k [")
    assert "| 17k [" in rows["| D5D at 3e-3"] and "| 4 of 8 |" in rows["| D5D at 3e-3"]
    assert rows["| D5D at 1e-3"].startswith("| D5D at 1e-3 | 8 | 2 of 8 | never [")
    assert "| 0 of 8 |" in rows["| D5D at 1e-3"]
    pair = next(line for line in text.splitlines() if line.startswith("| d5d-3e-3 vs "))
    assert "| 1.00 [1.00, 1.00] |" in pair and pair.endswith("| yes |")
    assert "| A |" in pair  # fewer steps to 195 at delta 0.5
    def minatar(page_text):
        return page_text.split("<!-- study:minatar -->")[1].split("<!-- /study:minatar -->")[0]

    before = (REPO / "docs" / "results" / "answers-that-hold.md").read_text()
    assert "training mean" in text
    assert minatar(text) == minatar(before)  # no MinAtar summary here: its table left as it is
    assert not (tmp_path / "figures" / "answers-that-hold-minatar.png").exists()


def test_the_minatar_panels_hold_each_arm_and_rate_iqm_per_summarised_game(tmp_path):
    """Breakout's C5D has per-seed means 1, 2, 3, 4, 10 at 1e-3 (IQM by hand: the middle
    three, 3.0; the mean is 4) and 10 x 5 at 3e-3 (10.0, an interval of width 0); Freeway's
    arm has no summary, so no Freeway panel; with no summary at all, no panel."""
    from qrl.analysis.study_hold import minatar_estimates, minatar_figure, minatar_panels

    hybrid = next(a for a in HOLD.arms if a.env == "minatar" and a.game == "breakout"
                  and a.key == "mn-breakout-reupload")
    freeway = next(a for a in HOLD.arms if a.env == "minatar" and a.game == "freeway")
    run = ArmRun(hybrid, {"1e-3": np.array([1.0, 2, 3, 4, 10]), "3e-3": np.full(5, 10.0)},
                 {"1e-3": [None] * 5, "3e-3": [None] * 5}, None, 10.0, "abc1234", 1000)
    runs = [run, (freeway, "not run")]
    panels = minatar_panels(runs, minatar_estimates(runs, reps=300))
    assert list(panels) == ["breakout"]
    (n1, _, p1, lo1, hi1), (n3, _, p3, lo3, hi3) = panels["breakout"]
    assert n1.endswith("@ 1e-3") and n3.endswith("@ 3e-3")
    assert p1 == pytest.approx(3.0) and lo1 < 3.0 < hi1
    assert (p3, lo3, hi3) == pytest.approx((10.0, 10.0, 10.0))
    minatar_figure(panels, tmp_path / "m.png")
    assert (tmp_path / "m.png").is_file()
    assert minatar_panels(runs[1:], minatar_estimates(runs[1:], reps=300)) == {}


# --- the policies study ---------------------------------------------------------------------

POLICIES = STUDIES["policies"]


def test_policies_arms_are_ppo_at_the_hold_budget_and_parse():
    """Every PPO arm's command is a PPO run the CLI accepts, at answers-that-hold's budget
    (200k env steps, an evaluation every 10k; 5 seeds x 1e-3, 3e-3 on MinAtar), and every
    pair names a PPO arm of this study and a DDQN arm of answers-that-hold."""
    from experiments import cartpole, minatar

    for arm in POLICIES.arms:
        module = cartpole if arm.env == "cartpole" else minatar
        argv = arm.argv()
        config = module.config_from_args(module.parser("ppo").parse_args(argv[argv.index(
            "--algo"):] if arm.env == "cartpole" else argv))
        assert config.algo == "ppo" and config.total_frames == 200_000
        if arm.env == "cartpole":
            assert config.seeds == 25 and config.seed == 0 and config.eval_every_frames == 10_000
    pqc = cartpole.config_from_args(cartpole.parser("ppo").parse_args(
        POLICIES.select(["ppo-pqc"])[0].argv()))
    assert pqc.env.num_envs == 5 and pqc.agent.lr == 1e-2
    assert dict(pqc.agent.group_lrs) == {"output_scale": 0.1}
    hold = {a.key for a in HOLD.arms}
    for mine, theirs in POLICIES.pairs:
        assert mine in {a.key for a in POLICIES.arms} and theirs in hold
    assert POLICIES.reference == "answers-that-hold"


def test_policies_report_sets_each_policy_against_its_q_function(tmp_path):
    """ppo-pqc (8 runs) reaches 195 at 10k-17k steps in every run; answers-that-hold's pqc
    (its DDQN arm, 8 runs) in 2 runs at 190k and 200k. By hand: PPO's 50% is its 4th
    smallest reach, 13k, DDQN's never; P(PPO run beats DDQN run) = 1 on the final means.
    The DDQN rows come from answers-that-hold's data folder beside the study's own."""
    from qrl.analysis.study_report import write_report

    data = tmp_path / "data"
    (data / "policies").mkdir(parents=True)
    (data / "answers-that-hold").mkdir()
    ppo = POLICIES.select(["ppo-pqc"])[0]
    dqn = HOLD.select(["pqc"])[0]
    fast = _hold_summary(ppo, [480.0 + k for k in range(8)],
                         [(10_000 + 1000 * k, None) for k in range(8)])
    slow = _hold_summary(dqn, [20.0 + k for k in range(8)],
                         [(190_000 + 10_000 * k if k < 2 else None, None) for k in range(8)])
    (data / "policies" / f"{ppo.name}.json").write_text(json.dumps(fast))
    (data / "answers-that-hold" / f"{dqn.name}.json").write_text(json.dumps(slow))
    page = tmp_path / "page.md"
    page.write_text((REPO / "docs" / "results" / "policies.md").read_text())
    written = write_report(POLICIES, POLICIES.arms, data / "policies", page, tmp_path / "f",
                           {}, None, deltas=(0.5, 0.9), reps=300)
    text = page.read_text()
    rows = {line.split(" | ")[0]: line for line in text.splitlines() if line.startswith("| pqc")}
    policy = rows["| pqc 4 qubits x 5 layers as a policy (PPO, CleanQRL's PPO config)"]
    assert policy.split(" | ")[1:3] == ["8", "8 of 8"] and policy.split(" | ")[3][:5] == "13k ["
    q = rows["| pqc 4 qubits x 5 layers, qrl's protocol (Q-function: answers-that-hold)"]
    assert q.split(" | ")[1:3] == ["8", "2 of 8"] and q.split(" | ")[3].startswith("never [")
    assert "| pqc 4 qubits x 5 layers, CleanQRL's protocol (Q-function: answers-that-hold) | "\
        "not run |" in text
    pair = next(line for line in text.splitlines() if line.startswith("| ppo-pqc vs pqc |"))
    assert "| 1.00 [1.00, 1.00] |" in pair and "| A |" in pair and pair.endswith("| yes |")
    assert not any(line.startswith("| ppo-pqc vs ppo") for line in text.splitlines())
    assert "`ppo-reup5" in text  # the commands table lists every arm
    assert (tmp_path / "f" / "policies-cartpole-curves.png") in written
    # no MinAtar summary here: its block is left as the page had it
    block = lambda t: t[t.index("<!-- study:policy-minatar -->"):]  # noqa: E731
    assert block(text) == block((REPO / "docs" / "results" / "policies.md").read_text())

"""The learning table reads a run folder's metrics: numbers checked by hand."""

import json

import numpy as np

from qrl.analysis.learning_table import learning_row, markdown, trailing_mean


def _run(tmp_path, agent, returns, frames, evals=()):
    run = tmp_path / "r"
    (run / "metrics").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(
        {"variant": "nature", "env": {"name": "breakout"}, "agent": agent}))
    lines = [{"kind": "train", "frames": f, "episode_return": r}
             for f, r in zip(frames, returns, strict=True)]
    lines += [{"kind": "eval", "frames": f, "episode_return": r} for f, r in evals]
    (run / "metrics" / "seed0.jsonl").write_text("\n".join(map(json.dumps, lines)) + "\n")
    return run


def test_trailing_mean_uses_only_episodes_up_to_the_mark():
    frames = np.arange(1, 301) * 1000.0
    returns = np.arange(300.0)
    assert trailing_mean(frames, returns, 150_000) == np.mean(np.arange(50.0, 150.0))
    assert trailing_mean(frames, returns, 400_000) is None  # not reached


def test_row_of_a_run_folder(tmp_path):
    returns = [1.0] * 10 + [5.0] * 190
    frames = [1000.0 * (i + 1) for i in range(200)]
    run = _run(tmp_path, {"optimizer": "rmsprop"}, returns, frames,
               evals=[(100_000, 4.0), (100_000, 6.0)])
    row = learning_row(run, (100_000, 1e6))
    assert row.protocol == "dopamine" and row.random_play == 1.0
    assert row.at_marks[0] == (10 * 1.0 + 90 * 5.0) / 100
    assert row.at_marks[1] is None and row.last100 == 5.0
    assert row.ratio_to_random() == 5.0
    assert row.evals == ((100_000, 5.0),)
    table = markdown([row], (100_000, 1e6))
    assert "| r | nature | dopamine | 0.20M | 1.00 | 4.60 |  | 5.00 | 5.0x |" in table


def test_protocol_names_the_atari_env_options_set():
    from qrl.train.runs import protocol_of

    assert protocol_of({"agent": {"optimizer": "rmsprop"}}) == "dopamine"
    assert protocol_of({"agent": {"optimizer": "rmsprop"},
                        "env": {"serve": True, "episodic_life": False}}) == "dopamine+serve"
    assert protocol_of({"agent": {}, "env": {"serve": True, "episodic_life": True}}) == \
        "paper+serve+life"
    assert protocol_of({"agent": {"target_update": "soft+hard"}, "env": {"serve": False}}) == \
        "released"


def test_a_finished_run_has_its_last_mark_though_its_last_episode_ended_short(tmp_path):
    """A run that trained its 200,000 frames but whose last episode ended at 199,000 shows
    the 200k mark (its last 100 episodes); the same metrics unfinished show no 200k mark."""
    returns = [float(i) for i in range(199)]
    frames = [1000.0 * (i + 1) for i in range(199)]
    run = _run(tmp_path, {}, returns, frames)
    config = json.loads((run / "config.json").read_text())
    (run / "config.json").write_text(json.dumps({**config, "total_frames": 200_000}))
    assert learning_row(run, (200_000,)).at_marks == (None,)
    (run / "results.json").write_text(json.dumps({"finished": True}))
    row = learning_row(run, (200_000,))
    assert row.at_marks == (float(np.mean(np.arange(99.0, 199.0))),)
    assert row.frames_done == 200_000

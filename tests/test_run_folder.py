"""A run folder is data: links are refused (never followed), saved offsets and counters are
checked against the files, and the report tools skip crafted files with one line.

Each test was checked against a planted bug: `open_in` without O_NOFOLLOW (the link
tests fail: the target is written), `check_offset` without its line-boundary or size test,
`check_counters` returning early, `runs.number` without its overflow/finiteness test (the
10^400 frame count raises OverflowError), `_read` opening without O_NONBLOCK and the
regular-file check (the FIFO test hangs until its timeout), and `make_figures` without
its per-figure guard.
"""

import json
import os
import subprocess
import sys

import pytest

from qrl.errors import ConfigError
from qrl.train.bookkeeping import check_counters
from qrl.train.logger import RunLogger
from qrl.train.safe_files import make_dirs, open_in, read_text, write_text


def test_a_linked_file_is_refused_and_its_target_untouched(tmp_path):
    target = tmp_path / "precious.txt"
    target.write_text("keep me")
    run = tmp_path / "run"
    (run / "metrics").mkdir(parents=True)
    (run / "metrics" / "seed0.jsonl").symlink_to(target)
    (run / "results.json").symlink_to(target)
    for mode in ("rb", "wb", "ab", "a+b"):
        with pytest.raises(ConfigError, match="is a link"):
            open_in(run, "metrics/seed0.jsonl", mode)
    with pytest.raises(ConfigError, match="is a link"):
        write_text(run, "results.json", "{}")
    assert target.read_text() == "keep me"


def test_a_linked_folder_on_the_way_is_refused(tmp_path):
    outside = tmp_path / "outside"
    outside.mkdir()
    run = tmp_path / "run"
    run.mkdir()
    (run / "metrics").symlink_to(outside)
    with pytest.raises(ConfigError, match="metrics is a link"):
        open_in(run, "metrics/seed0.jsonl", "a+b")
    with pytest.raises(ConfigError, match="is a link"):
        make_dirs(run, "metrics")
    assert list(outside.iterdir()) == []
    with pytest.raises(ConfigError, match="inside the run folder"):
        open_in(run, "../outside/x", "wb")


def test_a_fifo_is_refused_without_hanging(tmp_path):
    os.mkfifo(tmp_path / "seed0.jsonl")
    with pytest.raises(ConfigError, match="not a regular file"):
        read_text(tmp_path, "seed0.jsonl")


def test_the_run_logger_refuses_a_linked_metrics_file(tmp_path):
    target = tmp_path / "victim"
    target.write_text("x\n")
    (tmp_path / "run" / "metrics").mkdir(parents=True)
    (tmp_path / "run" / "metrics" / "seed0.jsonl").symlink_to(target)
    with pytest.raises(ConfigError, match="is a link"):
        RunLogger(tmp_path / "run", 1, tensorboard=False, offsets=[0])
    assert target.read_text() == "x\n"


def _logged(tmp_path, lines=(b'{"a": 1}\n', b'{"b": 2}\n')):
    (tmp_path / "metrics").mkdir()
    data = b"".join(lines)
    (tmp_path / "metrics" / "seed0.jsonl").write_bytes(data)
    return data


@pytest.mark.parametrize("offset", [-1, 10_000, 3, 1.5, "9", True, None])
def test_bad_saved_offsets_are_one_line_and_cut_nothing(tmp_path, offset):
    data = _logged(tmp_path)
    with pytest.raises(ConfigError, match="offset"):
        RunLogger(tmp_path, 1, tensorboard=False, offsets=[offset])
    assert (tmp_path / "metrics" / "seed0.jsonl").read_bytes() == data


def test_a_good_offset_keeps_exactly_the_lines_before_it(tmp_path):
    _logged(tmp_path)
    logger = RunLogger(tmp_path, 1, tensorboard=False, offsets=[9])
    logger.log(0, {"c": 3})
    logger.close()
    assert (tmp_path / "metrics" / "seed0.jsonl").read_bytes() == b'{"a": 1}\n{"c": 3}\n'


def test_no_offsets_means_the_records_start_afresh(tmp_path):
    """A run (or restart) without a checkpoint never appends to old records."""
    _logged(tmp_path)
    RunLogger(tmp_path, 1, tensorboard=False).close()
    assert (tmp_path / "metrics" / "seed0.jsonl").read_bytes() == b""


def test_offsets_of_another_seed_count_are_refused(tmp_path):
    _logged(tmp_path)
    with pytest.raises(ConfigError, match="2 seed"):
        RunLogger(tmp_path, 2, tensorboard=False, offsets=[0])


@pytest.mark.parametrize("meta", [
    {"episodes": [1, -1]}, {"episodes": [1]}, {"episodes": "12"},
    {"episodes": [0, 0], "step": -5}, {"episodes": [0, 0], "frames": 1e400},
    {"episodes": [0, 0], "solved_at": [None, "x"]}, {"episodes": [0, 0], "wall_s": "nan"},
])
def test_bad_saved_counters_are_one_line(meta):
    with pytest.raises(ConfigError, match="counters"):
        check_counters(meta, 2)


def test_good_saved_counters_pass():
    check_counters({"episodes": [3, 0], "step": 10, "frames": 40, "solved_at": [None, 5],
                    "wall_s": 1.5, "next_eval": 100}, 2)


def _report_run(root, name, variant, frames, seed_file=None):
    run = root / name
    (run / "metrics").mkdir(parents=True)
    (run / "config.json").write_text(json.dumps(
        {"variant": variant, "env": {"name": "CartPole-v1", "backend": "jax"}}))
    path = run / "metrics" / "seed0.jsonl"
    if seed_file == "fifo":
        os.mkfifo(path)
    else:
        path.write_text("".join(json.dumps({"kind": "train", "frames": f,
                                            "episode_return": 1.0}) + "\n" for f in frames)
                        + '{"kind": "train", "frames": 1' + "0" * 400 + ', "episode_return": 2}\n')
    return run


def _tool(*args, timeout=120):
    return subprocess.run([sys.executable, "-m", *args], capture_output=True, text=True,
                          timeout=timeout)


def test_plot_skips_a_huge_frame_count_and_refuses_a_linked_image(tmp_path):
    run = _report_run(tmp_path, "a", "mlp", range(10, 200, 10))
    victim = tmp_path / "victim"
    victim.write_text("keep")
    (run / "returns.png").symlink_to(victim)
    done = _tool("experiments.plot", str(run))
    assert done.returncode == 2 and "is a link" in done.stderr
    assert len(done.stderr.strip().splitlines()) == 1
    assert victim.read_text() == "keep"
    (run / "returns.png").unlink()
    done = _tool("experiments.plot", str(run))
    assert done.returncode == 0, done.stderr
    assert (run / "returns.png").read_bytes()[:4] == b"\x89PNG"


def test_report_tools_skip_a_fifo_seed_file_and_a_bad_variant(tmp_path):
    _report_run(tmp_path, "fifo", "mlp", (), seed_file="fifo")
    _report_run(tmp_path, "bad", "$\\frac{$", range(10, 200, 10))  # breaks mathtext
    _report_run(tmp_path, "good", "D5D", range(10, 200, 10))
    done = _tool("experiments.figures", str(tmp_path), "--out", str(tmp_path / "figs"))
    assert done.returncode == 0, done.stderr
    assert "not a regular file" in done.stderr
    assert (tmp_path / "figs" / "cartpole.png").is_file()
    done = _tool("experiments.learning_table", str(tmp_path / "fifo"), str(tmp_path / "good"))
    assert done.returncode == 0, done.stderr
    assert "| good | D5D | - | 190 steps |" in done.stdout


def test_one_failing_figure_does_not_stop_the_others(tmp_path, monkeypatch):
    from qrl.analysis import figures

    _report_run(tmp_path, "good", "D5D", range(10, 200, 10))
    real = figures.draw_figure

    def draw(spec, *args):
        if spec.name == "breakout":
            raise ValueError("a malformed run")
        return real(spec, *args)

    monkeypatch.setattr(figures, "draw_figure", draw)
    report = figures.make_figures(tmp_path, tmp_path / "figs")
    assert report.written == [tmp_path / "figs" / "cartpole.png"]
    assert any("figure breakout skipped" in n for n in report.notes)

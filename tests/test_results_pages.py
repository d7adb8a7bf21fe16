"""`make results`: the tables between a page's markers are rewritten, nothing else changes."""

from __future__ import annotations

import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from qrl.analysis.results_pages import ROWS, TABLES, markers, rewrite, write_pages
from qrl.errors import ConfigError

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs" / "results"


def _page(name: str, inside: str) -> str:
    start, end = markers(name)
    return f"# page\n\nabove, kept\n\n{start}\n{inside}\n{end}\n\nbelow, kept\n"


def test_rewrite_replaces_only_the_span_between_the_markers():
    text = _page("cartpole", "| old | table |") + _page("minatar", "| other |")
    new = rewrite(text, "cartpole", "| new | table |")
    assert new == text.replace("| old | table |", "| new | table |")
    assert rewrite(new, "cartpole", "| new | table |") == new  # idempotent


@pytest.mark.parametrize("text", ["no markers", _page("cartpole", "a") + _page("cartpole", "b"),
                                  "<!-- /results:cartpole -->\n<!-- results:cartpole -->\n"])
def test_rewrite_refuses_a_page_without_exactly_one_marker_pair(text):
    with pytest.raises(ConfigError):
        rewrite(text, "cartpole", "x")


def test_every_table_has_its_markers_in_the_repository_pages():
    for name in TABLES:
        page = DOCS / next(r.page for r in ROWS if r.table == name)
        start, end = markers(name)
        text = page.read_text()
        assert text.count(start) == 1 and text.count(end) == 1, page
        assert text.index(start) < text.index(end)


@pytest.mark.slow  # a real training run; the page's table is tested from fixtures in the fast suite
def test_quick_run_rewrites_the_table_from_a_real_run(tmp_path):
    docs = tmp_path / "docs"
    docs.mkdir()
    before = _page("cartpole", "| stale | row |")
    (docs / "cartpole.md").write_text(before)
    runs = tmp_path / "runs"
    cmd = [sys.executable, "-m", "experiments.results", "--quick", "--only", "cartpole-mlp",
           "--runs", str(runs), "--docs", str(docs)]
    done = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    after = (docs / "cartpole.md").read_text()
    start, end = markers("cartpole")
    head, rest = after.split(start)
    inside, tail = rest.split(end)
    assert head == before.split(start)[0] and tail == before.split(end)[1]  # outside untouched
    assert "stale" not in inside
    assert "python -m experiments.cartpole --variant mlp --seeds 5 --steps 1000" in inside
    row = next(line for line in inside.splitlines() if line.startswith("| mlp (classical)"))
    cells = [c.strip() for c in row.strip("|").split("|")]
    assert cells[2] == "5" and cells[3] == "1,000"  # seeds and steps from results.json
    assert "commit " in inside and "cores" in inside
    # a second call reuses the finished run and writes the same table
    again = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert again.returncode == 0 and "reusing" in again.stderr
    assert (docs / "cartpole.md").read_text() == after


def test_unknown_row_is_one_error_line(tmp_path):
    done = subprocess.run([sys.executable, "-m", "experiments.results", "--only", "nope",
                           "--runs", str(tmp_path)], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 2 and len(done.stderr.strip().splitlines()) == 1


def _outside(text: str, name: str) -> tuple[str, str]:
    start, end = markers(name)
    return text.split(start)[0], text.split(end)[1]


@pytest.mark.slow  # every row at --quick budgets: a few minutes on 2 cores
def test_quick_run_of_every_row_rewrites_only_the_marked_tables(tmp_path):
    docs = tmp_path / "results"
    shutil.copytree(DOCS, docs)
    done = subprocess.run([sys.executable, "-m", "experiments.results", "--quick",
                           "--runs", str(tmp_path / "runs"), "--docs", str(docs)],
                          cwd=ROOT, capture_output=True, text=True, timeout=1200)
    assert done.returncode == 0, done.stderr[-2000:]
    for page in DOCS.glob("*.md"):  # not data/ (the studies' summaries)
        before, after = page.read_text(), (docs / page.name).read_text()
        names = [n for n in TABLES if markers(n)[0] in before]
        if not names:
            assert after == before, page.name
        for name in names:
            assert _outside(after, name) == _outside(before, name), page.name
            assert after != before and "--quick" in after, page.name


def _fake_cartpole_run(runs: Path, key: str, returns: list[float]) -> None:
    run = runs / key
    run.mkdir(parents=True)
    (run / "results.json").write_text(json.dumps({
        "finished": True, "seeds": len(returns), "frames": 100_000, "wall_s": 80.0,
        "mean_last100_return": returns, "final_eval_return": [9.5] * len(returns),
        "solved_at_frames": [None] * len(returns), "seeds_solved": 0}))


def test_a_table_with_a_row_missing_is_left_alone_unless_partial(tmp_path):
    docs, runs = tmp_path / "docs", tmp_path / "runs"
    docs.mkdir()
    before = _page("cartpole", "| old | table |")
    (docs / "cartpole.md").write_text(before)
    _fake_cartpole_run(runs, "cartpole-mlp", [201.0, 187.0])
    mlp = [r for r in ROWS if r.key == "cartpole-mlp"]
    assert write_pages(docs, mlp, runs, False, "header") == []
    assert (docs / "cartpole.md").read_text() == before
    assert write_pages(docs, mlp, runs, False, "header", partial=True) == [docs / "cartpole.md"]
    inside = (docs / "cartpole.md").read_text().split(markers("cartpole")[0])[1]
    assert "| 201, 187 |" in inside and "old" not in inside
    _fake_cartpole_run(runs, "cartpole-D5D", [150.0, 99.0])
    (docs / "cartpole.md").write_text(before)
    assert write_pages(docs, mlp, runs, False, "header") == [docs / "cartpole.md"]
    text = (docs / "cartpole.md").read_text()
    assert text.index("| D5D (hybrid)") < text.index("| mlp (classical)")  # both rows, in order
